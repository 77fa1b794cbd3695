//! `cnerf view`: a live view of a scene or of an edit script in the browser.
//!
//! The server ([`server`]) renders on request ([`frame`]: coarse while the camera moves, refined
//! when it stops, superseded renders cancelled); the page (`page.html`, `viewer.js`, embedded in
//! the binary, no build step and nothing from outside) orbits, pans and zooms, draws the scene box
//! and the script's regions and placements ([`overlay`]), reads world points under the cursor,
//! and exports the camera as a nerfstudio `camera_path.json`. An edit script is re-planned and
//! re-run in memory whenever its file changes ([`source`]).

pub mod frame;
pub mod overlay;
pub mod server;
pub mod source;

pub use server::{serve, App, FrameConfig};
pub use source::{load_run, load_script, watch_script, Loaded, ViewState};
