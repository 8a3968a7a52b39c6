//! The `lidarflow` binary: the command line and the benchmarks behind
//! `lidarflow bench`, on top of the library.

mod allocator;
mod bench;
mod cli;

fn main() -> std::process::ExitCode {
    allocator::keep_freed_memory();
    cli::main()
}
