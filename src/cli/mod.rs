//! Command-line interface: one file per subcommand.

mod bench;
mod convert;
mod demos;
mod eval;
mod export;
mod inspect;
mod merge;
mod pretrain_clip;
mod run;
mod tokenize;
mod tokenizer;
mod train;

use clap::{Parser, Subcommand};

/// CLIPort: a language-conditioned pick-and-place agent in a simulated tabletop.
#[derive(Parser)]
#[command(name = "cliport", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one episode from a free instruction and print every pick and place.
    Run(run::RunArgs),
    /// Evaluate an agent over tasks × instruction templates × seeds.
    Eval(eval::EvalArgs),
    /// Join the shard reports of one sweep into one report.
    Merge(merge::MergeArgs),
    /// Record scripted-expert demonstrations: one file per successful episode.
    Demos(demos::DemosArgs),
    /// Time the stages: tabletop, CLIP, model, evaluation throughput.
    Bench(bench::BenchArgs),
    /// Fine-tune the CLIPort streams (CLIP frozen) on oracle demonstrations.
    Train(train::TrainArgs),
    /// Pretrain a small "tabletop CLIP" contrastively on simulator renders.
    PretrainClip(pretrain_clip::PretrainClipArgs),
    /// Turn a `cliport train` checkpoint into a self-contained weights folder.
    Export(export::ExportArgs),
    /// Convert an original CLIPort checkpoint (.ckpt) into a safetensors file.
    Convert(convert::ConvertArgs),
    /// List a weight file's tensors and say which model preset it matches.
    Inspect(inspect::InspectArgs),
    /// Show CLIP's token ids for a prompt (warns and cuts beyond 77 tokens).
    Tokenize(tokenize::TokenizeArgs),
    /// Build CLIP's tokenizer.json from OpenAI's BPE merges file.
    Tokenizer(tokenizer::TokenizerArgs),
    /// Print the version.
    Version,
}

pub fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result: anyhow::Result<()> = match cli.command {
        Command::Run(args) => run::main(args),
        Command::Eval(args) => eval::run(args),
        Command::Merge(args) => merge::run(args),
        Command::Demos(args) => demos::main(args),
        Command::Bench(args) => bench::main(args),
        Command::Train(args) => train::main(args),
        Command::PretrainClip(args) => pretrain_clip::main(args),
        Command::Export(args) => export::main(args),
        Command::Convert(args) => convert::run(&args),
        Command::Inspect(args) => inspect::run(&args),
        Command::Tokenize(args) => tokenize::run(&args),
        Command::Tokenizer(args) => tokenizer::run(&args),
        Command::Version => {
            println!("cliport {}", env!("CARGO_PKG_VERSION"));
            Ok(())
        }
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
