//! How decide() lets a profiler look at its stages without doing anything else: each stage runs
//! inside `M::measure`, which for the plain act ([`Unmetered`]) only calls the stage. The
//! profiler's meter (`diagnostics::stages`) reads clocks and multiply-add counters.

/// Measures one stage of decide().
pub trait Meter {
    /// What one measurement gives (`()` when nothing is measured).
    type Reading: Default + Send;
    fn measure<T>(f: impl FnOnce() -> T) -> (T, Self::Reading);
}

/// The meter of a plain act(): measures nothing.
pub struct Unmetered;

impl Meter for Unmetered {
    type Reading = ();
    fn measure<T>(f: impl FnOnce() -> T) -> (T, ()) {
        (f(), ())
    }
}

/// One reading per stage of decide().
#[derive(Debug, Clone, Default)]
pub struct Readings<R> {
    /// Padding the image for the transport streams.
    pub padding: R,
    pub attention: R,
    pub pick_softmax: R,
    /// The rotated crops around the pick.
    pub crops: R,
    pub query: R,
    pub key: R,
    pub correlation: R,
    pub place_softmax: R,
}
