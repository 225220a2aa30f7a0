//! The simulated tabletop (spec `tasks.md` §1, §5, §10): rapier bodies for the table and the
//! objects, settling, and the suction pick-and-place primitive.

pub mod assets;
mod kit_outlines;
mod primitive;
mod push;
mod rope;
mod suction;
mod visual;
mod world;

pub use kit_outlines::{kit_outline, KitOutline, Loop, KIT_OUTLINES, KIT_SHAPE_COUNT};
pub use primitive::Primitive;
pub use push::{BLADE_SIZE, PUSH_SPEED};
pub use rope::{CARRY_SPEED, ROPE_LIFT};
pub use suction::{PrimitiveOutcome, Touch, LIFT_HEIGHT};
pub use visual::{inside_loops, Outline, SceneItem, VisualPart, VisualShape};
pub use world::{
    ObjectId, ObjectKind, SettleOutcome, SimError, World, OBS_Z_MAX, RELEASE_MIN_STEPS, REST_SPEED,
    SETTLE_BUDGET, TASK_Z_MAX, TIME_STEP,
};
