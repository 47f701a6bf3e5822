//! Voice answers kept with their episode: the recording of what was said
//! (a WAV), in the episode database, deleted with the episode or after
//! `voice.keep_days`, whichever comes first.

use super::clip::Clip;
use crate::controller::EpisodeId;
use chrono::{DateTime, Utc};
use rusqlite::params;

/// Keeps the episode's recording (one per episode; a second replaces it).
pub fn save(c: &mut rusqlite::Connection, ep: EpisodeId, at: DateTime<Utc>, clip: &Clip) -> rusqlite::Result<()> {
    c.execute(
        "INSERT INTO voice_answers (episode_id, at_ms, seconds, utterances, wav) VALUES (?1, ?2, ?3, ?4, ?5)
         ON CONFLICT (episode_id) DO UPDATE SET at_ms = ?2, seconds = ?3, utterances = ?4, wav = ?5",
        params![ep.0 as i64, at.timestamp_millis(), clip.seconds(), clip.utterances as i64, clip.wav()],
    )?;
    Ok(())
}

/// Deletes recordings older than `keep_days` (and any whose episode is
/// gone); how many.
pub fn sweep(c: &mut rusqlite::Connection, keep_days: u32, now: DateTime<Utc>) -> rusqlite::Result<usize> {
    let before = now.timestamp_millis() - i64::from(keep_days) * 86_400_000;
    let old = c.execute("DELETE FROM voice_answers WHERE at_ms < ?1", [before])?;
    let orphans = c.execute(
        "DELETE FROM voice_answers WHERE episode_id NOT IN (SELECT id FROM episodes)",
        [],
    )?;
    Ok(old + orphans)
}

/// The recording kept for an episode (tests).
#[cfg(any(test, feature = "internals"))]
pub fn load(c: &mut rusqlite::Connection, ep: EpisodeId) -> rusqlite::Result<Option<Vec<u8>>> {
    use rusqlite::OptionalExtension as _;
    c.query_row(
        "SELECT wav FROM voice_answers WHERE episode_id = ?1",
        [ep.0 as i64],
        |r| r.get(0),
    )
    .optional()
}
