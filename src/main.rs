//! The `lidarflow` binary: the command line and the benchmarks behind
//! `lidarflow bench`, on top of the library.

mod bench;
mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}
