//! Command-line interface: one file per subcommand.

mod bench;
mod demos;
mod pretrain_clip;
mod run;
mod train;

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
    /// Fine-tune the CLIPort streams (CLIP frozen) on oracle demonstrations.
    Train(train::TrainArgs),
    /// Pretrain a small "tabletop CLIP" contrastively on simulator renders.
    PretrainClip(pretrain_clip::PretrainClipArgs),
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
        Command::Train(args) => train::main(args),
        Command::PretrainClip(args) => pretrain_clip::main(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
