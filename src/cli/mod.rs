//! Command-line interface: one file per subcommand.

mod act;
mod bench;
mod calibrate_clip;
mod convert;
mod demos;
mod eval;
mod export;
mod fuse;
mod inspect;
mod merge;
mod observation_arg;
mod pretrain_clip;
mod probe;
mod progress;
mod run;
mod tokenize;
mod tokenizer;
mod train;
mod weights_args;

use clap::{Parser, Subcommand};
use cliport::threads::THREADS_ENV;

/// CLIPort: a language-conditioned pick-and-place agent in a simulated tabletop.
#[derive(Parser)]
#[command(name = "cliport", version, about, long_about = None)]
struct Cli {
    /// Threads each tensor operation may use (default: every core). act() runs its key stream
    /// beside the attention stream already; the small shipped bundle acts fastest with 1, as
    /// its operations are too short to split well.
    /// Without it (and without RAYON_NUM_THREADS), weights that state a network acting fastest
    /// with fewer threads (in config.json or the export's metadata; the shipped `fast` bundle: 1)
    /// get those.
    #[arg(long, global = true, value_parser = clap::value_parser!(u16).range(1..))]
    threads: Option<u16>,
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
    /// Fuse an RGB-D capture folder (cameras.json, colour and depth images) into an observation.
    Fuse(fuse::FuseArgs),
    /// Fuse an RGB-D capture folder and print the learned agent's pick and place.
    Act(act::ActArgs),
    /// Grounding probe: does the learned pick follow the instruction's colours and shapes?
    Probe(probe::ProbeArgs),
    /// Time the stages: tabletop, CLIP, model, evaluation throughput.
    Bench(bench::BenchArgs),
    /// Fine-tune the CLIPort streams (CLIP frozen) on oracle demonstrations.
    Train(train::TrainArgs),
    /// Pretrain a small "tabletop CLIP" contrastively on simulator renders.
    PretrainClip(pretrain_clip::PretrainClipArgs),
    /// Recompute a frozen CLIP's BatchNorm statistics on training observations.
    CalibrateClip(calibrate_clip::CalibrateClipArgs),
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

/// The library looks for the shipped bundle in `$CLIPORT_WEIGHTS`, `./weights/` and above the
/// running program. The binary also knows the source tree it was built from: when none of
/// those holds the bundle (an installed `cliport` run from elsewhere) and that tree still
/// does, it names it through `$CLIPORT_WEIGHTS` (only the binary embeds a build path).
fn find_the_built_bundle() {
    use cliport::bundle::{default_bundle, BUNDLE_WEIGHTS, DEFAULT_BUNDLE, WEIGHTS_ENV};
    if std::env::var_os(WEIGHTS_ENV).is_some() || matches!(default_bundle(), Ok(Some(_))) {
        return;
    }
    let built = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("weights")
        .join(DEFAULT_BUNDLE);
    if built.join(BUNDLE_WEIGHTS).is_file() {
        // Before any other thread exists.
        std::env::set_var(WEIGHTS_ENV, built);
    }
}

pub fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    // Every command reuses the memory its tensors freed instead of faulting in fresh pages:
    // a training step allocates the same tensors again and again, and so does an act() (a
    // full-size act took 4.48–4.53 s with this and 6.25–6.64 s without, its peak RSS 3.1–3.3
    // against 2.9 GiB: docs/performance.md). candle's element-wise operations run on the
    // thread that asks for them: its pool's workers would spin-wait between operations and
    // serialise the act()'s two streams, and training shards its batches itself.
    cliport::allocator::keep_freed_memory();
    cliport::threads::inline_elementwise_ops();
    find_the_built_bundle();
    if let Some(n) = cli.threads {
        // Read once, when candle builds its thread pools (no tensor work has happened yet, and
        // no other thread exists that could read the environment concurrently).
        std::env::set_var(THREADS_ENV, n.to_string());
    }
    // Commands that may run a learned agent fix the count from its weights' preference
    // (`prefer_threads_for`); every other command fixes it now, to every core.
    let agent_commands = matches!(
        cli.command,
        Command::Run(_)
            | Command::Eval(_)
            | Command::Demos(_)
            | Command::Bench(_)
            | Command::Probe(_)
            | Command::Act(_)
    );
    if !agent_commands {
        cliport::threads::fix_op_threads(None);
    }
    let result: anyhow::Result<()> = match cli.command {
        Command::Run(args) => run::main(args),
        Command::Eval(args) => eval::run(args),
        Command::Merge(args) => merge::run(args),
        Command::Demos(args) => demos::main(args),
        Command::Bench(args) => bench::main(args),
        Command::Probe(args) => probe::main(args),
        Command::Fuse(args) => fuse::main(args),
        Command::Act(args) => act::main(args),
        Command::Train(args) => train::main(args),
        Command::PretrainClip(args) => pretrain_clip::main(args),
        Command::CalibrateClip(args) => calibrate_clip::main(args),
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
            eprintln!("error: {}", error_chain(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// Gives the learned agent of `spec` the per-operation thread count its network prefers
/// ([`cliport::eval::preferred_op_threads`]) unless the user chose one (`--threads` or
/// RAYON_NUM_THREADS). Call it before any tensor work: candle sizes its thread pool once.
pub(crate) fn prefer_threads_for(spec: &cliport::eval::AgentSpec) {
    // Still single-threaded here: nothing reads the environment concurrently.
    cliport::threads::fix_op_threads(cliport::eval::preferred_op_threads(spec));
}

/// The error and its causes joined by `: `, leaving out a cause whose text the message before
/// it already contains (library errors often say their source in their own message).
fn error_chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::error_chain;

    #[test]
    fn a_cause_already_in_the_message_is_said_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file");
        let e = anyhow::Error::new(io).context("cannot read `x`: No such file");
        assert_eq!(error_chain(&e), "cannot read `x`: No such file");
        let e = anyhow::anyhow!("disk full").context("writing `y`");
        assert_eq!(error_chain(&e), "writing `y`: disk full");
    }
}
