//! Per-stage time and multiply-adds of one act() (`cliport bench --stages model`): the profiler's
//! [`Meter`] reads the wall clock and the per-thread multiply-add counter ([`crate::nn::work`])
//! around each stage of the same `decide_metered` a plain act runs unmetered.

use super::process::process_cpu_time;
use crate::model::{Cliport, Decision, EncodedInstruction, Meter, Readings};
use crate::nn::work::{counted_work, Work};
use candle_core::{Result, Tensor};
use std::time::{Duration, Instant};

/// Wall-clock time of each stage of one act().
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct StageTimes {
    pub encode_text: Duration,
    pub attention: Duration,
    pub pick_softmax: Duration,
    pub crops: Duration,
    pub query: Duration,
    pub key: Duration,
    pub correlation: Duration,
    pub place_softmax: Duration,
    pub total: Duration,
    /// Process CPU time (all threads) of the whole act, where the OS reports it.
    pub cpu_total: Duration,
    /// Multiply-adds of the convolutions of each stream ([`crate::nn::work`]).
    pub macs: StageMacs,
}

/// Multiply-adds of one act()'s convolutions, per stage: counted from the layer shapes, and
/// those the chosen algorithms computed (fewer where Winograd ran).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct StageMacs {
    pub attention: u64,
    pub query: u64,
    pub key: u64,
    pub attention_computed: u64,
    pub query_computed: u64,
    pub key_computed: u64,
}

/// One stage's wall time and multiply-adds.
#[derive(Debug, Clone, Copy, Default)]
pub struct Stage {
    pub time: Duration,
    pub macs: Work,
}

/// The profiler's meter.
pub struct Timed;

impl Meter for Timed {
    type Reading = Stage;
    fn measure<T>(f: impl FnOnce() -> T) -> (T, Stage) {
        let t = Instant::now();
        let (v, macs) = counted_work(f);
        (
            v,
            Stage {
                time: t.elapsed(),
                macs,
            },
        )
    }
}

impl StageTimes {
    fn from_readings(r: &Readings<Stage>) -> Self {
        Self {
            attention: r.attention.time,
            pick_softmax: r.pick_softmax.time,
            crops: r.padding.time + r.crops.time,
            query: r.query.time,
            key: r.key.time,
            correlation: r.correlation.time,
            place_softmax: r.place_softmax.time,
            macs: StageMacs {
                attention: r.attention.macs.implied,
                query: r.query.macs.implied,
                key: r.key.macs.implied,
                attention_computed: r.attention.macs.computed,
                query_computed: r.query.macs.computed,
                key_computed: r.key.macs.computed,
            },
            ..Default::default()
        }
    }
}

/// [`Cliport::decide`] with its stages timed; `encode_text` is what the caller spent encoding
/// (zero when the encoding was cached), and counts in the total.
pub fn profile_decide(
    model: &Cliport,
    img: &Tensor,
    l: &EncodedInstruction,
    encode_text: Duration,
) -> Result<(Decision, StageTimes)> {
    let start = Instant::now();
    let cpu0 = process_cpu_time();
    let (d, readings) = model.decide_metered::<Timed>(img, l)?;
    let mut times = StageTimes::from_readings(&readings);
    times.encode_text = encode_text;
    times.total = encode_text + start.elapsed();
    if let (Some(a), Some(b)) = (cpu0, process_cpu_time()) {
        times.cpu_total = b.saturating_sub(a);
    }
    Ok((d, times))
}
