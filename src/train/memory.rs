//! How much memory a training run needs, estimated before it starts, so that a batch the
//! machine cannot hold is refused with the numbers instead of failing (or swapping) later.
//!
//! The per-sample figure is the activation memory the autograd graph keeps until the
//! backward pass. It was measured (peak RSS of `cliport bench --stages train`, batch 1 against
//! 8 and 1 against 4, on this project's development machine): 108 MB per sample for `fast`
//! (width 1/16 on the 160×80 grid) and 329 MB at 4× its width. It scales with the grid's
//! area and, through the channels, about linearly with the width; the fit of those two
//! points is what [`sample_bytes`] computes.

use crate::model::ModelConfig;

/// Estimated bytes of activations one sample adds to a training update of `cfg`.
pub fn sample_bytes(cfg: &ModelConfig) -> u64 {
    let area = (cfg.in_shape.0 * cfg.in_shape.1) as f64 / (160.0 * 80.0);
    let width = cfg.width_mult / 0.0625;
    (108e6 * area * (0.33 + 0.67 * width)) as u64
}

/// Estimated bytes of a whole run: `cache_bytes` of decoded demonstrations, the network
/// (≈ 105 MB for `fast`, scaled like a sample), and `batch` samples.
pub fn run_bytes(cfg: &ModelConfig, batch: usize, cache_bytes: u64) -> u64 {
    let s = sample_bytes(cfg);
    cache_bytes + s + s.saturating_mul(batch as u64)
}

/// Physical memory of this machine (`MemTotal` of `/proc/meminfo`), where the OS reports it.
pub fn physical_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = s.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_estimate_reproduces_its_two_measurements_and_grows_with_width_and_batch() {
        let fast = ModelConfig::fast();
        let mb = |b: u64| b as f64 / 1e6;
        assert!((mb(sample_bytes(&fast)) - 108.0).abs() < 1.0);
        let wide = ModelConfig {
            width_mult: 0.25,
            ..ModelConfig::fast()
        };
        assert!((mb(sample_bytes(&wide)) - 329.0).abs() < 5.0);
        assert!(sample_bytes(&ModelConfig::cliport()) > 10 * sample_bytes(&wide));
        assert!(run_bytes(&fast, 8, 0) > run_bytes(&fast, 1, 0));
        assert_eq!(run_bytes(&fast, 1, 1000) - run_bytes(&fast, 1, 0), 1000);
    }
}
