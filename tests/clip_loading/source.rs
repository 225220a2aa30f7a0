//! `ClipSource`: a tiny CLIP as a local directory, in the hub cache layout and inside a
//! torch-zip checkpoint; broken files give the documented errors.

use crate::torch_writer::{self, contiguous_strides, f16_storage, f32_storage, i64_storage, View};
use candle_core::{DType, Device, Tensor};
use cliport::checkpoint::{formula_tensor, CheckpointError, StateDict};
use cliport::clip::{ClipConfig, ClipError, ClipSource, LoadedClip};
use std::path::{Path, PathBuf};

fn tokenizer_json() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("weights/clip-tokenizer/tokenizer.json")
}

/// The tiny CLIP's state dict with formula weights (f32; `num_batches_tracked` int64).
fn tiny_state_dict(cfg: &ClipConfig) -> StateDict {
    let entries = cfg
        .state_dict_keys()
        .into_iter()
        .map(|(k, shape)| {
            let t = if k.ends_with("num_batches_tracked") {
                Tensor::new(0i64, &Device::Cpu)
            } else {
                Tensor::from_vec(formula_tensor(&k, &shape), shape.as_slice(), &Device::Cpu)
            }
            .expect("tensor");
            (k, t)
        })
        .collect();
    StateDict::new(entries, "tiny formula CLIP")
}

fn write_dir(dir: &Path, cfg: &ClipConfig, sd: &StateDict) {
    std::fs::create_dir_all(dir).expect("mkdir");
    std::fs::write(
        dir.join("config.json"),
        serde_json::to_string_pretty(cfg).expect("json"),
    )
    .expect("config");
    sd.save_safetensors(&dir.join("model.safetensors"))
        .expect("safetensors");
    std::fs::copy(tokenizer_json(), dir.join("tokenizer.json")).expect("tokenizer");
}

/// Text feature and layer4 map of a loaded CLIP on a fixed prompt and image.
fn outputs(l: &LoadedClip) -> (Vec<f32>, Vec<f32>) {
    let ids = l
        .tokenizer
        .encode("put the red block in the green bowl")
        .expect("ids");
    let ids = Tensor::from_vec(ids, (1, 77), &Device::Cpu).expect("ids");
    let (feat, emb) = l.clip.encode_text(&ids).expect("text");
    assert_eq!(emb.dims(), &[1, 77, l.config.transformer_width]);
    let img = Tensor::arange(0f32, (3 * 64 * 64) as f32, &Device::Cpu)
        .and_then(|t| t.reshape((1, 3, 64, 64)))
        .and_then(|t| (t / 12288.0)?.sin())
        .expect("image");
    let (last, ims) = l.clip.prepool(&img).expect("prepool");
    let chans = l.config.prepool_channels();
    for (im, c) in ims.iter().zip(chans) {
        assert_eq!(im.dim(1).expect("dim"), c);
    }
    assert_eq!(last.dims(), &[1, l.config.vision_out_channels(), 2, 2]);
    let v = |t: &Tensor| {
        t.flatten_all()
            .and_then(|t| t.to_vec1::<f32>())
            .expect("f32")
    };
    (v(&feat), v(&last))
}

fn max_rel(a: &[f32], b: &[f32]) -> f32 {
    let m = b.iter().fold(0f32, |m, v| m.max(v.abs()));
    a.iter().zip(b).fold(0f32, |w, (x, y)| w.max((x - y).abs())) / m
}

#[test]
fn local_dir_and_hub_cache_layout() {
    let cfg = ClipConfig::tiny();
    let sd = tiny_state_dict(&cfg);
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("tiny-clip");
    write_dir(&dir, &cfg, &sd);
    let from_dir = ClipSource::Dir(dir.clone())
        .load(&Device::Cpu)
        .expect("load dir");
    assert_eq!(from_dir.config, cfg);
    let reference = outputs(&from_dir);

    // The same files in the hub cache layout: models--ORG--NAME/{refs/main, snapshots/REV/...}.
    let cache = tmp.path().join("hub");
    let repo = cache.join("models--test--tiny-clip");
    let snap = repo.join("snapshots").join("0123abcd");
    write_dir(&snap, &cfg, &sd);
    std::fs::create_dir_all(repo.join("refs")).expect("refs");
    std::fs::write(repo.join("refs/main"), "0123abcd").expect("ref");
    let hub = ClipSource::Hub {
        id: "test/tiny-clip".into(),
        revision: "main".into(),
        cache_dir: Some(cache.clone()),
        offline: true,
    };
    let from_hub = hub.load(&Device::Cpu).expect("load from hub cache");
    assert_eq!(outputs(&from_hub), reference);

    // Not cached and offline: the error names the id and says how to pass a directory.
    let missing = ClipSource::Hub {
        id: "test/not-there".into(),
        revision: "main".into(),
        cache_dir: Some(cache),
        offline: true,
    };
    match missing.load(&Device::Cpu) {
        Err(e @ ClipError::Hub { .. }) => {
            let msg = e.to_string();
            assert!(
                msg.contains("test/not-there") && msg.contains("directory"),
                "{msg}"
            );
        }
        Err(e) => panic!("expected a hub error, got {e}"),
        Ok(_) => panic!("expected a hub error, got a model"),
    }
}

#[test]
fn clip_inside_a_torch_checkpoint() {
    let cfg = ClipConfig::tiny();
    let sd = tiny_state_dict(&cfg);
    let prefix = "attention.attn_stream_two.clip_rn50";
    // As released: ≥2-d CLIP weights in float16, the rest float32, plus non-CLIP keys.
    let mut views = Vec::new();
    let mut storages = Vec::new();
    let mut add = |key: String, t: &Tensor, half: bool| {
        let shape = t.dims().to_vec();
        let s = if t.dtype() == DType::I64 {
            i64_storage(&[t.to_scalar::<i64>().expect("i64")])
        } else {
            let v = t
                .flatten_all()
                .and_then(|t| t.to_vec1::<f32>())
                .expect("f32");
            if half {
                f16_storage(&v)
            } else {
                f32_storage(&v)
            }
        };
        views.push(View {
            key,
            storage: storages.len(),
            offset: 0,
            strides: contiguous_strides(&shape),
            shape,
        });
        storages.push(s);
    };
    let other = Tensor::ones((4, 3), DType::F32, &Device::Cpu).expect("t");
    add(
        "attention.attn_stream_one.conv1.0.weight".into(),
        &other,
        false,
    );
    for (k, t) in sd.iter() {
        add(format!("{prefix}.{k}"), t, t.rank() >= 2);
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let path = tmp.path().join("tiny.ckpt");
    torch_writer::write(&path, &views, &storages, true).expect("write ckpt");

    let src = ClipSource::Checkpoint {
        path: path.clone(),
        prefix: prefix.into(),
        config: cfg.clone(),
    };
    let from_ckpt = src.load(&Device::Cpu).expect("load from ckpt");
    let dir = tmp.path().join("dir");
    write_dir(&dir, &cfg, &sd);
    let from_dir = ClipSource::Dir(dir).load(&Device::Cpu).expect("dir");
    let (a, b) = (outputs(&from_ckpt), outputs(&from_dir));
    // float16 weights: close to the float32 model, not equal.
    let (e_text, e_img) = (max_rel(&a.0, &b.0), max_rel(&a.1, &b.1));
    assert!(e_text < 2e-2 && e_img < 2e-2, "{e_text} {e_img}");
    assert!(e_text > 0.0, "the f16 copy should differ a little");

    // A wrong prefix lists what the file has.
    let wrong = ClipSource::Checkpoint {
        path,
        prefix: "transport.nope".into(),
        config: cfg,
    };
    match wrong.load(&Device::Cpu) {
        Err(ClipError::Checkpoint(CheckpointError::NotFound { what, .. })) => {
            assert!(
                what.contains("attention.attn_stream_two.clip_rn50"),
                "{what}"
            )
        }
        Err(e) => panic!("expected NotFound, got {e}"),
        Ok(_) => panic!("expected NotFound"),
    }
}

fn load_err(dir: &Path) -> ClipError {
    match ClipSource::Dir(dir.to_path_buf()).load(&Device::Cpu) {
        Err(e) => e,
        Ok(_) => panic!("{} should not load", dir.display()),
    }
}

#[test]
fn broken_clip_dirs() {
    let cfg = ClipConfig::tiny();
    let sd = tiny_state_dict(&cfg);
    let tmp = tempfile::tempdir().expect("tempdir");

    let d = tmp.path().join("no-tokenizer");
    write_dir(&d, &cfg, &sd);
    std::fs::remove_file(d.join("tokenizer.json")).expect("rm");
    assert!(
        matches!(load_err(&d), ClipError::MissingFile { ref missing, .. } if missing == "tokenizer.json")
    );

    // Wrong shapes and a missing and an extra tensor: one error lists all of them.
    let d = tmp.path().join("wrong-shape");
    let mut entries: Vec<(String, Tensor)> =
        sd.iter().map(|(k, t)| (k.to_string(), t.clone())).collect();
    entries.retain(|(k, _)| k != "ln_final.bias");
    for (k, t) in entries.iter_mut() {
        if k == "visual.conv1.weight" || k == "text_projection" {
            *t = Tensor::zeros((2, 2), DType::F32, &Device::Cpu).expect("t");
        }
    }
    entries.push((
        "visual.extra".into(),
        Tensor::zeros(3, DType::F32, &Device::Cpu).expect("t"),
    ));
    write_dir(&d, &cfg, &StateDict::new(entries, "wrong"));
    match load_err(&d) {
        ClipError::Checkpoint(CheckpointError::Mismatch {
            missing,
            unexpected,
            wrong_shape,
            ..
        }) => {
            assert_eq!(missing.len(), 1);
            assert_eq!(missing[0].0, "ln_final.bias");
            assert_eq!(unexpected, vec!["visual.extra".to_string()]);
            let keys: Vec<&str> = wrong_shape.iter().map(|w| w.key.as_str()).collect();
            assert_eq!(keys, vec!["text_projection", "visual.conv1.weight"]);
        }
        e => panic!("expected a mismatch, got {e}"),
    }

    let d = tmp.path().join("truncated");
    write_dir(&d, &cfg, &sd);
    let raw = std::fs::read(d.join("model.safetensors")).expect("read");
    std::fs::write(d.join("model.safetensors"), &raw[..raw.len() / 3]).expect("write");
    assert!(matches!(
        load_err(&d),
        ClipError::Checkpoint(CheckpointError::Format { .. } | CheckpointError::Rule { .. })
    ));

    let d = tmp.path().join("bad-config");
    write_dir(&d, &cfg, &sd);
    std::fs::write(d.join("config.json"), "{\"embed_dim\": 16,").expect("write");
    assert!(matches!(load_err(&d), ClipError::Config { .. }));
    std::fs::write(
        d.join("config.json"),
        "{\"vision_config\": {}, \"text_config\": {}}",
    )
    .expect("write");
    assert!(load_err(&d).to_string().contains("ClipVit"));

    let d = tmp.path().join("bad-tokenizer");
    write_dir(&d, &cfg, &sd);
    std::fs::write(d.join("tokenizer.json"), "{not json").expect("write");
    assert!(matches!(load_err(&d), ClipError::Tokenizer { .. }));
}

#[test]
fn tokenizer_json_is_reproducible() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("weights/clip-tokenizer");
    let merges =
        cliport::clip::read_merges(&root.join("bpe_simple_vocab_16e6.txt.gz")).expect("merges");
    let built = cliport::clip::build_tokenizer_json(merges).expect("build");
    let shipped = std::fs::read_to_string(root.join("tokenizer.json")).expect("shipped");
    assert!(
        built == shipped,
        "weights/clip-tokenizer/tokenizer.json differs from a fresh build; see its MANIFEST"
    );
}

#[test]
fn hugging_face_vit_dir() {
    let cfg_json = serde_json::json!({
        "projection_dim": 8,
        "vision_config": {
            "hidden_size": 16, "intermediate_size": 32, "num_hidden_layers": 2,
            "num_attention_heads": 2, "image_size": 32, "patch_size": 8, "hidden_act": "quick_gelu"
        }
    });
    let mut keys: Vec<(String, Vec<usize>)> = vec![
        (
            "embeddings.patch_embedding.weight".into(),
            vec![16, 3, 8, 8],
        ),
        ("embeddings.class_embedding".into(), vec![16]),
        ("embeddings.position_embedding.weight".into(), vec![17, 16]),
        ("pre_layrnorm.weight".into(), vec![16]),
        ("pre_layrnorm.bias".into(), vec![16]),
        ("post_layernorm.weight".into(), vec![16]),
        ("post_layernorm.bias".into(), vec![16]),
    ];
    for l in 0..2 {
        let p = format!("encoder.layers.{l}");
        for n in ["q_proj", "k_proj", "v_proj", "out_proj"] {
            keys.push((format!("{p}.self_attn.{n}.weight"), vec![16, 16]));
            keys.push((format!("{p}.self_attn.{n}.bias"), vec![16]));
        }
        for n in ["layer_norm1", "layer_norm2"] {
            keys.push((format!("{p}.{n}.weight"), vec![16]));
            keys.push((format!("{p}.{n}.bias"), vec![16]));
        }
        keys.push((format!("{p}.mlp.fc1.weight"), vec![32, 16]));
        keys.push((format!("{p}.mlp.fc1.bias"), vec![32]));
        keys.push((format!("{p}.mlp.fc2.weight"), vec![16, 32]));
        keys.push((format!("{p}.mlp.fc2.bias"), vec![16]));
    }
    let entries = keys
        .iter()
        .map(|(k, s)| {
            let name = format!("vision_model.{k}");
            let t = Tensor::from_vec(formula_tensor(&name, s), s.as_slice(), &Device::Cpu)
                .expect("tensor");
            (name, t)
        })
        .collect();
    let tmp = tempfile::tempdir().expect("tempdir");
    std::fs::write(tmp.path().join("config.json"), cfg_json.to_string()).expect("config");
    StateDict::new(entries, "vit")
        .save_safetensors(&tmp.path().join("model.safetensors"))
        .expect("save");
    let vit = cliport::clip::ClipVit::from_hf_dir(tmp.path(), &Device::Cpu).expect("load ViT");
    assert_eq!(vit.config().patch_size, 8);
    // Same numbers as building it on formula weights directly.
    let vb = candle_nn::VarBuilder::from_backend(
        Box::new(cliport::checkpoint::FormulaBackend::new()),
        DType::F32,
        Device::Cpu,
    );
    let direct = cliport::clip::ClipVit::new(vit.config(), vb.pp("vision_model")).expect("vit");
    let img = Tensor::ones((1, 3, 40, 24), DType::F32, &Device::Cpu).expect("img");
    let a = vit.feature_maps(&img, &[1]).expect("maps");
    let b = direct.feature_maps(&img, &[1]).expect("maps");
    assert_eq!(a[0].dims(), &[1, 16, 5, 3]);
    let d = (&a[0] - &b[0])
        .and_then(|t| t.abs())
        .and_then(|t| t.flatten_all())
        .and_then(|t| t.max(0))
        .and_then(|t| t.to_scalar::<f32>())
        .expect("diff");
    assert_eq!(d, 0.0);
    // The RN50 loader refuses this directory with a pointer to ClipVit.
    std::fs::copy(tokenizer_json(), tmp.path().join("tokenizer.json")).expect("tok");
    assert!(load_err(tmp.path()).to_string().contains("ClipVit"));
}
