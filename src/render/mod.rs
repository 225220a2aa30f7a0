//! Observations of the tabletop: the top-down colour and height maps (spec `tasks.md` §3),
//! pixel ↔ world conversion, and pictures for people.

pub mod picture;
mod topdown;
mod visual;

pub use topdown::{
    shade, top_down, top_down_with, Background, RaySampling, SceneItem, TopDown, SAMPLE_REACH,
    SHADING, SUBSAMPLES, TABLE_ALBEDO, TABLE_RENDERED,
};
pub use visual::{inside_loops, Outline, OutlineIndex, VisualPart, VisualShape};
