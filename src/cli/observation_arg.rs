//! `--observation topdown|cameras`, shared by `run`, `eval`, `demos` and `bench`: what the agent
//! sees (the library's [`ObservationSource`]); the expert and the rewards are the same either way.

use clap::Args;
use cliport::render::ObservationSource;

#[derive(Args, Debug, Clone, Copy)]
pub struct ObservationArg {
    /// What the agent sees: `topdown` (the top-down maps of vertical ray casts) or `cameras`
    /// (the original benchmark's three RealSense D415 views rendered at 640×480 and fused into
    /// the same maps, cameras/ravens-d415.json). The scripted expert and the rewards read the
    /// simulator either way.
    #[arg(long, value_name = "topdown|cameras", default_value = "topdown", value_parser = parse_observation)]
    pub observation: ObservationSource,
}

fn parse_observation(s: &str) -> Result<ObservationSource, String> {
    s.parse()
        .map_err(|e: cliport::render::UnknownObservation| e.to_string())
}
