//! Pictures for people: one PNG per episode step (colour map, pick and place heatmaps, the
//! chosen action), an animated GIF per episode, and a bar chart per sweep.

mod chart;
mod error;
mod font;
mod gif;
mod heatmap;
mod marks;
mod recorder;
mod step;

pub use chart::{reward_chart_image, reward_chart_svg, write_reward_chart, Bar};
pub use error::VizError;
pub use gif::{encode_gif, write_gif};
pub use heatmap::{heat_color, overlay_heatmap};
pub use recorder::EpisodeRecorder;
pub use step::{step_picture, write_png, StepCaption, PANEL_SCALE};
