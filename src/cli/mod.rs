//! Command-line interface: one file per subcommand.

mod bench;
mod demos;
mod run;

use clap::{Parser, Subcommand};

mod tokenizer;

/// CLIPort: a language-conditioned pick-and-place agent in a simulated tabletop.
#[derive(Parser)]
#[command(name = "cliport", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the version and the modules this build contains.
    Version,
    /// Record scripted-expert demonstrations: one file per successful episode.
    Demos(demos::DemosArgs),
    /// Run one episode from a free instruction and print every pick and place.
    Run(run::RunArgs),
    /// Time reset, render, one pick-and-place and whole expert episodes per task.
    Bench(bench::BenchArgs),
    /// Build CLIP's tokenizer.json from OpenAI's BPE merges file.
    Tokenizer(tokenizer::TokenizerArgs),
}

pub fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result: anyhow::Result<()> = match cli.command {
        Command::Version => {
            println!("cliport {}", env!("CARGO_PKG_VERSION"));
            Ok(())
        }
        Command::Demos(args) => demos::main(args),
        Command::Run(args) => run::main(args),
        Command::Bench(args) => bench::main(args),
        Command::Tokenizer(args) => tokenizer::run(&args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
