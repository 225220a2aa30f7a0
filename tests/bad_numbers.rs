//! Bad numbers given to `act()`: NaN or infinite heights, and observations of the wrong size,
//! are errors that say what is wrong, never an action.

use cliport::agent::AgentError;
use cliport::vocab::{Observation, OBS_H, OBS_W};
use cliport::{Agent, CliportAgent};

const INSTRUCTION: &str = "pack all the red blocks into the brown box";

fn agent() -> CliportAgent {
    CliportAgent::load("weights/tabletop-fast/model.safetensors".as_ref(), None)
        .expect("the shipped bundle loads")
}

fn refused(agent: &mut CliportAgent, obs: &Observation) -> String {
    match agent.act(obs, INSTRUCTION) {
        Err(e @ AgentError::Observation(_)) => e.to_string(),
        Err(e) => panic!("refused for another reason: {e}"),
        Ok(a) => panic!("acted on a bad observation: {a:?}"),
    }
}

#[test]
fn nan_and_infinite_heights_are_errors_not_actions() {
    let mut agent = agent();
    assert!(agent.act(&Observation::empty(), INSTRUCTION).is_ok());
    for (bad, cell) in [
        (f32::NAN, 0),
        (f32::INFINITY, 777),
        (f32::NEG_INFINITY, OBS_H * OBS_W - 1),
    ] {
        let mut obs = Observation::empty();
        obs.height[cell] = bad;
        let e = refused(&mut agent, &obs);
        assert!(
            e.contains(&format!("row {}, column {}", cell / OBS_W, cell % OBS_W)),
            "{e}"
        );
    }
}

#[test]
fn a_wrong_size_observation_names_the_expected_size() {
    let mut agent = agent();
    let mut small = Observation::empty();
    small.color.truncate(100 * 3);
    small.height.truncate(100);
    let e = refused(&mut agent, &small);
    assert!(
        e.contains("320×160") && e.contains("153600 colour values"),
        "{e}"
    );
    let mut big = Observation::empty();
    big.height.push(0.0);
    let e = refused(&mut agent, &big);
    assert!(
        e.contains("51200 heights") && e.contains("51201 heights"),
        "{e}"
    );
}
