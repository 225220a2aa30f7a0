//! `cliport tokenizer`: build CLIP's `tokenizer.json` from OpenAI's merges file (this is how
//! `weights/clip-tokenizer/` was made; see its MANIFEST).

use anyhow::{Context, Result};
use std::path::PathBuf;

/// Build CLIP's BPE tokenizer (tokenizer.json) from OpenAI's merges file.
#[derive(clap::Args)]
pub struct TokenizerArgs {
    /// OpenAI's `bpe_simple_vocab_16e6.txt.gz` (or the unpacked .txt), as shipped with CLIP.
    #[arg(long)]
    pub merges: PathBuf,
    /// Output directory; `tokenizer.json` is written (atomically) inside it.
    #[arg(long, default_value = "weights/clip-tokenizer")]
    pub out: PathBuf,
}

pub fn run(args: &TokenizerArgs) -> Result<()> {
    let merges = cliport::clip::read_merges(&args.merges)?;
    let json = cliport::clip::build_tokenizer_json(merges)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let target = args.out.join("tokenizer.json");
    cliport::atomic_file::atomic_write(&target, json.as_bytes())
        .with_context(|| format!("writing {}", target.display()))?;
    // Check what was written loads and knows CLIP's special tokens.
    cliport::clip::ClipTokenizer::from_file(&target)?;
    println!("wrote {} ({} bytes)", target.display(), json.len());
    Ok(())
}
