//! Whether the fused training ops serve a call. While gradients are tracked (on the CPU, in
//! f32) the layers use one op with its own backward per convolution, BatchNorm, fusion and
//! resize; [`with_op_by_op`] turns that off on the calling thread, so that the same network
//! runs as candle's op-by-op graph. That is the reference the whole-network gradient tests
//! compare the fused network against.

use std::cell::Cell;

thread_local! {
    static OP_BY_OP: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f` with the fused training ops off on this thread: every layer builds candle's
/// op-by-op graph instead (slower; the same values and gradients up to float rounding).
pub fn with_op_by_op<R>(f: impl FnOnce() -> R) -> R {
    let before = OP_BY_OP.with(|c| c.replace(true));
    let r = f();
    OP_BY_OP.with(|c| c.set(before));
    r
}

/// Whether the fused training ops may serve calls on this thread.
pub(crate) fn fused_ops_on() -> bool {
    !OP_BY_OP.with(|c| c.get())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_switch_holds_inside_and_is_restored_after() {
        assert!(fused_ops_on());
        let inside = with_op_by_op(|| (fused_ops_on(), with_op_by_op(fused_ops_on)));
        assert_eq!(inside, (false, false));
        assert!(fused_ops_on());
    }
}
