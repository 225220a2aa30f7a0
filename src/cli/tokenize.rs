//! `cliport tokenize`: show how CLIP tokenizes a prompt (ids and BPE pieces). A prompt over
//! CLIP's 77-token context is cut, keeping the end token, with a warning — the rule every
//! command that feeds prompts to CLIP follows (the original raises an error instead).

use anyhow::Result;
use cliport::clip::{ClipTokenizer, CONTEXT_LENGTH};

/// Print the CLIP token ids of a prompt.
#[derive(clap::Args)]
pub struct TokenizeArgs {
    /// The instruction, e.g. "pack all the blue blocks into the brown box".
    pub prompt: String,
    /// Also print the BPE pieces (byte-level form, `</w>` marks word ends).
    #[arg(long)]
    pub pieces: bool,
}

/// Ids of `prompt` for CLIP, cut to 77 tokens with a warning on stderr when too long.
pub fn ids_with_warning(tok: &ClipTokenizer, prompt: &str) -> Result<Vec<u32>> {
    let (ids, cut) = tok.encode_truncated(prompt)?;
    if cut {
        let n = tok.encode_unpadded(prompt)?.len();
        eprintln!(
            "warning: the prompt has {n} tokens; CLIP reads {CONTEXT_LENGTH}, so it was cut \
             after {} tokens (the original CLIPort would stop with an error)",
            CONTEXT_LENGTH - 2
        );
    }
    Ok(ids)
}

pub fn run(args: &TokenizeArgs) -> Result<()> {
    let tok = ClipTokenizer::bundled()?;
    let ids = ids_with_warning(&tok, &args.prompt)?;
    let used = ids.iter().rposition(|&i| i != 0).map_or(0, |p| p + 1);
    println!(
        "{}",
        ids[..used]
            .iter()
            .map(|i| i.to_string())
            .collect::<Vec<_>>()
            .join(" ")
    );
    if args.pieces {
        println!("{}", tok.pieces(&args.prompt)?.join(" "));
    }
    Ok(())
}
