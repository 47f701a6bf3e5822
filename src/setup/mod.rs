//! `nuni setup`: a guided first run in the browser (the bedside display,
//! or a phone on the same network with the one-time code). It finds the
//! camera, logs in and opens its substream, then writes the configuration
//! and the secrets the way the service reads them, checks them as
//! `check-config` would, and starts the service. Run again, it changes
//! one part of the file and keeps the rest (comments and the user's own
//! edits).
//!
//! Pure where it can be: `edit` (the TOML document), `code` (the one-time
//! code); I/O at the edges: `files` (the root's files and modes), `camera`
//! (the camera and its stream), `server` (the page and its API).

pub mod camera;
pub mod code;
pub mod contacts;
pub mod drill;
pub mod edit;
pub mod files;
pub mod hear;
pub mod look;
pub mod needs;
pub mod options;
pub mod server;
pub mod write;
