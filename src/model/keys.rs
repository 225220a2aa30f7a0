//! The state-dict keys and shapes a configuration expects (`../parity/keys.tsv` for
//! `cliport`), in the original's order, computed from the config without building the model —
//! what loading and `cliport inspect` check a weight file against.

use super::config::ModelConfig;
use super::fusion::StreamFusionKind;
use crate::vocab::OBS_CHANNELS;

/// (key, shape) pairs; BatchNorm `num_batches_tracked` entries have shape `[]` and are the
/// only integer tensors.
pub fn state_dict_keys(cfg: &ModelConfig) -> Vec<(String, Vec<usize>)> {
    let mut keys = Vec::new();
    let (sw, dd) = (cfg.spatial_widths(), cfg.decoder_dims());
    let spatial = |keys: &mut Vec<(String, Vec<usize>)>, p: &str, out: usize| {
        keys.push((
            format!("{p}.conv1.0.weight"),
            vec![sw.conv1, OBS_CHANNELS, 3, 3],
        ));
        keys.push((format!("{p}.conv1.0.bias"), vec![sw.conv1]));
        let mut c = sw.conv1;
        for (i, &o) in sw.layers.iter().enumerate() {
            stage(keys, &format!("{p}.layer{}", i + 1), c, [o; 3]);
            c = o;
        }
        stage(
            keys,
            &format!("{p}.conv2"),
            c,
            [sw.head_mid, sw.head_mid, out],
        );
    };
    let semantic = |keys: &mut Vec<(String, Vec<usize>)>, p: &str, out: usize| {
        for (k, s) in cfg.clip.state_dict_keys() {
            keys.push((format!("{p}.clip_rn50.{k}"), s));
        }
        let half = dd.clip[3] / 2;
        for (i, c) in [half, dd.dec[0], dd.dec[1]].iter().enumerate() {
            keys.push((format!("{p}.lang_proj{}.weight", i + 1), vec![*c, dd.lang]));
            keys.push((format!("{p}.lang_proj{}.bias", i + 1), vec![*c]));
        }
        keys.push((format!("{p}.conv1.0.weight"), vec![half, dd.clip[3], 3, 3]));
        let ups = [
            (dd.clip[2] + half, dd.dec[0]),
            (dd.clip[1] + dd.dec[0], dd.dec[1]),
            (dd.clip[0] + dd.dec[1], dd.dec[2]),
        ];
        for (i, &(cin, cout)) in ups.iter().enumerate() {
            let q = format!("{p}.up{}.conv.double_conv", i + 1);
            let mid = cin / 2;
            keys.push((format!("{q}.0.weight"), vec![mid, cin, 3, 3]));
            keys.push((format!("{q}.0.bias"), vec![mid]));
            batchnorm(keys, &format!("{q}.1"), mid);
            keys.push((format!("{q}.3.weight"), vec![cout, mid, 3, 3]));
            keys.push((format!("{q}.3.bias"), vec![cout]));
            batchnorm(keys, &format!("{q}.4"), cout);
            lateral(
                keys,
                &format!("{p}.lat_fusion{}", i + 1),
                dd.dec[i] + dd.lat[i],
                dd.dec[i],
            );
        }
        for i in 0..3 {
            stage(
                keys,
                &format!("{p}.layer{}", i + 1),
                dd.dec[2 + i],
                [dd.dec[3 + i]; 3],
            );
            lateral(
                keys,
                &format!("{p}.lat_fusion{}", i + 4),
                dd.dec[3 + i] + dd.lat[3 + i],
                dd.dec[3 + i],
            );
        }
        keys.push((format!("{p}.conv2.0.weight"), vec![out, dd.dec[5], 1, 1]));
        keys.push((format!("{p}.conv2.0.bias"), vec![out]));
    };
    spatial(&mut keys, "attention.attn_stream_one", 1);
    semantic(&mut keys, "attention.attn_stream_two", 1);
    fusion(&mut keys, "attention.fusion", cfg.attn_fusion, 1);
    let out = cfg.trans_out_dim;
    spatial(&mut keys, "transport.key_stream_one", out);
    semantic(&mut keys, "transport.key_stream_two", out);
    spatial(&mut keys, "transport.query_stream_one", out);
    semantic(&mut keys, "transport.query_stream_two", out);
    fusion(&mut keys, "transport.fusion_key", cfg.trans_fusion, out);
    fusion(&mut keys, "transport.fusion_query", cfg.trans_fusion, out);
    keys
}

/// ConvBlock (`.0`, projection shortcut) + IdentityBlock (`.1`).
fn stage(keys: &mut Vec<(String, Vec<usize>)>, p: &str, c_in: usize, f: [usize; 3]) {
    for (b, cin) in [(0, c_in), (1, f[2])] {
        keys.push((format!("{p}.{b}.conv1.weight"), vec![f[0], cin, 1, 1]));
        keys.push((format!("{p}.{b}.conv2.weight"), vec![f[1], f[0], 3, 3]));
        keys.push((format!("{p}.{b}.conv3.weight"), vec![f[2], f[1], 1, 1]));
        if b == 0 {
            keys.push((format!("{p}.0.shortcut.0.weight"), vec![f[2], c_in, 1, 1]));
        }
    }
}

fn batchnorm(keys: &mut Vec<(String, Vec<usize>)>, p: &str, c: usize) {
    for n in ["weight", "bias", "running_mean", "running_var"] {
        keys.push((format!("{p}.{n}"), vec![c]));
    }
    keys.push((format!("{p}.num_batches_tracked"), vec![]));
}

fn lateral(keys: &mut Vec<(String, Vec<usize>)>, p: &str, c_in: usize, c_out: usize) {
    keys.push((format!("{p}.conv.1.weight"), vec![c_out, c_in, 1, 1]));
}

fn fusion(keys: &mut Vec<(String, Vec<usize>)>, p: &str, kind: StreamFusionKind, out: usize) {
    if kind == StreamFusionKind::Conv {
        keys.push((format!("{p}.conv.1.weight"), vec![out, 2 * out, 1, 1]));
    }
}

/// The parity fixtures' formula weights for every key of `cfg` as a state dict
/// (`num_batches_tracked` = 0 as int64), e.g. to write a weight file for tests.
pub fn formula_state_dict(cfg: &ModelConfig) -> candle_core::Result<crate::checkpoint::StateDict> {
    let dev = candle_core::Device::Cpu;
    let mut entries = Vec::new();
    for (k, shape) in state_dict_keys(cfg) {
        let t = if k.ends_with("num_batches_tracked") {
            candle_core::Tensor::zeros((), candle_core::DType::I64, &dev)?
        } else {
            candle_core::Tensor::from_vec(
                crate::checkpoint::formula_tensor(&k, &shape),
                shape.as_slice(),
                &dev,
            )?
        };
        entries.push((k, t));
    }
    Ok(crate::checkpoint::StateDict::new(
        entries,
        format!("formula weights ({})", cfg.name),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    #[test]
    fn listing_equals_what_the_tiny_model_requests() {
        let cfg = ModelConfig::tiny();
        let (_, requested) = crate::model::Cliport::formula_with_requests(&cfg).unwrap();
        let requested: BTreeMap<String, Vec<usize>> = requested.into_iter().collect();
        let listed: BTreeMap<String, Vec<usize>> = state_dict_keys(&cfg)
            .into_iter()
            .filter(|(k, _)| !k.ends_with("num_batches_tracked"))
            .collect();
        assert_eq!(requested, listed);
    }
}
