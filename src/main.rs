//! The `cliport` command: wires the library's modules into subcommands (one file each in `cli/`).

mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}
