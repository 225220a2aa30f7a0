//! CLIP parity: tokenizer ids, text tower and RN50 prepool maps against the original's outputs
//! on formula weights (copy `attention.attn_stream_two.clip_rn50`). Every input (prompts, tokens,
//! image, weight prefix) is read from the fixture files.

use crate::common::{fixture_dir, rel_err};
use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use cliport::checkpoint::FormulaBackend;
use cliport::clip::{Clip, ClipConfig, ClipError, ClipTokenizer};
use std::collections::HashMap;

const LIMIT: f32 = 1e-4;

fn load(name: &str) -> HashMap<String, Tensor> {
    let p = fixture_dir().join(name);
    candle_core::safetensors::load(&p, &Device::Cpu)
        .unwrap_or_else(|e| panic!("cannot read fixture {}: {e}", p.display()))
}

fn json(name: &str) -> serde_json::Value {
    let p = fixture_dir().join(name);
    let text = std::fs::read_to_string(&p)
        .unwrap_or_else(|e| panic!("cannot read fixture {}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{} is not JSON: {e}", p.display()))
}

fn ids_of(t: &Tensor) -> Vec<u32> {
    t.to_dtype(DType::I64)
        .and_then(|t| t.flatten_all())
        .and_then(|t| t.to_vec1::<i64>())
        .expect("integer tensor")
        .into_iter()
        .map(|v| v as u32)
        .collect()
}

#[test]
fn clip_tokenizer_ids() {
    let meta = json("tokenizer.json");
    let tensors = load("tokenizer.safetensors");
    let rows = tensors["token_ids"].clone();
    let tok = ClipTokenizer::bundled().expect("bundled tokenizer");
    let prompts = meta["prompts"].as_array().expect("prompts");
    let mut checked = 0;
    for p in prompts {
        let prompt = p["prompt"].as_str().expect("prompt text");
        let n = p["n_tokens_with_sot_eot"].as_u64().expect("n_tokens") as usize;
        if p["status"] == "ok" {
            let row = p["row"].as_u64().expect("row") as usize;
            let want = ids_of(&rows.get(row).expect("row"));
            let got = tok.encode(prompt).expect("encode");
            assert_eq!(
                got,
                want,
                "prompt {prompt:?}: pieces {:?}",
                tok.pieces(prompt)
            );
            let pieces: Vec<String> = p["bpe_pieces"]
                .as_array()
                .expect("pieces")
                .iter()
                .map(|v| v.as_str().unwrap_or_default().to_string())
                .collect();
            assert_eq!(tok.pieces(prompt).expect("pieces"), pieces, "{prompt:?}");
        } else {
            // Rejected by the reference: we reject it too, and the untruncated ids agree.
            match tok.encode(prompt) {
                Err(ClipError::TooLong { tokens, .. }) => assert_eq!(tokens, n),
                other => panic!("expected TooLong for {prompt:?}, got {other:?}"),
            }
            let name = p["untruncated_tensor"].as_str().expect("tensor name");
            let want = ids_of(&tensors[name]);
            assert_eq!(tok.encode_unpadded(prompt).expect("ids"), want);
            let (cut, was_cut) = tok.encode_truncated(prompt).expect("truncated");
            assert!(was_cut);
            assert_eq!(&cut[..76], &want[..76]);
            assert_eq!(cut[76], cliport::clip::EOT_TOKEN);
        }
        checked += 1;
    }
    assert_eq!(checked, prompts.len());
    assert!(checked >= 12);
}

fn formula_clip(prefix: &str) -> (Clip, std::sync::Arc<FormulaBackend>) {
    let backend = std::sync::Arc::new(FormulaBackend::new());
    let vb = VarBuilder::from_backend(
        Box::new(SharedBackend(backend.clone())),
        DType::F32,
        Device::Cpu,
    );
    let clip = Clip::new(&ClipConfig::rn50(), vb.pp(prefix)).expect("build CLIP");
    (clip, backend)
}

/// Lets the test keep a handle on the backend to read the requested keys afterwards.
struct SharedBackend(std::sync::Arc<FormulaBackend>);

impl candle_nn::var_builder::SimpleBackend for SharedBackend {
    fn get(
        &self,
        s: candle_core::Shape,
        name: &str,
        h: candle_nn::Init,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        self.0.get(s, name, h, dtype, dev)
    }
    fn get_unchecked(&self, name: &str, dtype: DType, dev: &Device) -> candle_core::Result<Tensor> {
        self.0.get_unchecked(name, dtype, dev)
    }
    fn contains_tensor(&self, name: &str) -> bool {
        self.0.contains_tensor(name)
    }
}

fn check(name: &str, ours: &Tensor, reference: &Tensor, worst: &mut Vec<(String, f32)>) {
    assert_eq!(ours.dims(), reference.dims(), "{name}: shape");
    let a = ours
        .flatten_all()
        .and_then(|t| t.to_vec1::<f32>())
        .expect("f32");
    let b = reference
        .flatten_all()
        .and_then(|t| t.to_vec1::<f32>())
        .expect("f32");
    let (err, at) = rel_err(&a, &b);
    println!("{name:40} max|Δ|/max|ref| = {err:.3e} (at flat index {at})");
    worst.push((name.to_string(), err));
}

#[test]
fn clip_text_and_prepool() {
    let meta = json("clip.json");
    let prefix = meta["clip_copy"].as_str().expect("clip_copy");
    let fx = load("clip.safetensors");
    let (clip, backend) = formula_clip(prefix);
    let mut errs = Vec::new();

    // Every key the model reads must be one of keys.tsv, with its shape.
    let keys = std::fs::read_to_string(fixture_dir().join("keys.tsv")).expect("keys.tsv");
    let shapes: HashMap<&str, &str> = keys
        .lines()
        .skip(1)
        .filter_map(|l| {
            let mut it = l.split('\t');
            Some((it.next()?, it.next()?))
        })
        .collect();
    for (k, dims) in backend.requested() {
        let want = shapes
            .get(k.as_str())
            .unwrap_or_else(|| panic!("{k} not in keys.tsv"));
        let got = if dims.is_empty() {
            "scalar".to_string()
        } else {
            dims.iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join("x")
        };
        assert_eq!(&got, want, "shape of {k}");
    }
    // ... and the config's key list is exactly keys.tsv's, in order.
    let listed: Vec<String> = ClipConfig::rn50()
        .state_dict_keys()
        .into_iter()
        .map(|(k, _)| format!("{prefix}.{k}"))
        .collect();
    let tsv: Vec<String> = keys
        .lines()
        .skip(1)
        .filter_map(|l| l.split('\t').next())
        .filter(|k| k.starts_with(&format!("{prefix}.")))
        .map(String::from)
        .collect();
    assert_eq!(listed, tsv);

    let (feat, emb) = clip.encode_text(&fx["text_tokens"]).expect("encode_text");
    check("text_feat", &feat, &fx["text_feat"], &mut errs);
    check("text_emb", &emb, &fx["text_emb"], &mut errs);
    let fast = clip
        .encode_text_feature(&fx["text_tokens"])
        .expect("encode_text_feature");
    check(
        "text_feat (encode_text_feature)",
        &fast,
        &fx["text_feat"],
        &mut errs,
    );

    let (last, ims) = clip.prepool(&fx["image_input"]).expect("prepool");
    assert_eq!(ims.len(), 8);
    let names = [
        "visual_im0_stem_relu1",
        "visual_im1_stem_relu2",
        "visual_im2_stem_relu3",
        "visual_im3_stem_avgpool",
        "visual_im4_layer1",
        "visual_im5_layer2",
        "visual_im6_layer3",
        "visual_im7_layer4",
    ];
    for (im, name) in ims.iter().zip(names) {
        let reference = &fx[name];
        let k = reference.dim(1).expect("channels");
        let ours = im.narrow(1, 0, k).expect("narrow");
        check(name, &ours, reference, &mut errs);
        let chmean = im.mean((2, 3)).and_then(|t| t.flatten_all()).expect("mean");
        check(
            &format!("{name}_chmean"),
            &chmean,
            &fx[&format!("{name}_chmean")],
            &mut errs,
        );
    }
    assert_eq!(last.dims(), ims[7].dims());
    for (name, e) in &errs {
        assert!(*e <= LIMIT, "{name}: {e:.3e} > {LIMIT:e}");
    }
}
