//! Parity with the original CLIPort: `cargo test --release --test parity`.
//!
//! Fixtures are read from `tests/fixtures/parity/` or from `$CLIPORT_PARITY_DIR` (same file names
//! and layout); every input is read from the fixture files.

mod clip;
mod common;
mod model;
