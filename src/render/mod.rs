//! Observations of the tabletop: the top-down colour and height maps (spec `tasks.md` §3),
//! pixel ↔ world conversion, and pictures for people.

mod outline_index;
pub mod picture;
mod topdown;
mod view;

pub use outline_index::OutlineIndex;
pub use topdown::{
    shade, top_down, top_down_with, Background, RaySampling, TopDown, SAMPLE_REACH, SHADING,
    SUBSAMPLES, TABLE_ALBEDO, TABLE_RENDERED,
};
pub use view::WorldView;
