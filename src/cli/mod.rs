//! Command-line interface: one file per subcommand.

mod bench;
mod demos;
mod run;
mod eval;
mod merge;

use clap::{Parser, Subcommand};

mod tokenize;
mod convert;
mod inspect;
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
    /// Show CLIP's token ids for a prompt (warns and cuts beyond 77 tokens).
    Tokenize(tokenize::TokenizeArgs),
    Eval(eval::EvalArgs),
    Merge(merge::MergeArgs),
    /// Convert an original CLIPort checkpoint (.ckpt) into a safetensors file.
    Convert(convert::ConvertArgs),
    /// List a weight file's tensors and say which model preset it matches.
    Inspect(inspect::InspectArgs),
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
        Command::Tokenize(args) => tokenize::run(&args),
        Command::Eval(args) => eval::run(args),
        Command::Merge(args) => merge::run(args),
        Command::Convert(args) => convert::run(&args),
        Command::Inspect(args) => inspect::run(&args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
