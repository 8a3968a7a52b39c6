//! The `lidarflow` binary; everything lives in the library's `cli` module.

fn main() -> std::process::ExitCode {
    lidarflow::cli::main()
}
