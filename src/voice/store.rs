//! Voice answers kept with their episode: the recording of what was said
//! (a WAV), in the episode database, deleted with the episode or after
//! `voice.keep_days`, whichever comes first.

use super::clip::Clip;
use crate::controller::EpisodeId;
use chrono::{DateTime, Utc};
use rusqlite::params;

/// Keeps the episode's recording (one per episode; a second replaces it).
pub fn save(
    c: &mut rusqlite::Connection,
    ep: EpisodeId,
    at: DateTime<Utc>,
    clip: &Clip,
) -> rusqlite::Result<()> {
    c.execute(
        "INSERT INTO voice_answers (episode_id, at_ms, seconds, utterances, wav) VALUES (?1, ?2, ?3, ?4, ?5)
         ON CONFLICT (episode_id) DO UPDATE SET at_ms = ?2, seconds = ?3, utterances = ?4, wav = ?5",
        params![ep.0 as i64, at.timestamp_millis(), clip.seconds(), clip.utterances as i64, clip.wav()],
    )?;
    Ok(())
}

/// Deletes recordings older than `keep_days` (and any whose episode is
/// gone); how many.
pub fn sweep(
    c: &mut rusqlite::Connection,
    keep_days: u32,
    now: DateTime<Utc>,
) -> rusqlite::Result<usize> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::Store;
    use chrono::Duration;

    fn episode(c: &rusqlite::Connection, id: i64, at: DateTime<Utc>) {
        c.execute(
            "INSERT INTO episodes (id, cue, path, started_ms) VALUES (?1, 'possible_collapse', 'pose', ?2)",
            params![id, at.timestamp_millis()],
        )
        .unwrap();
    }

    #[test]
    fn a_recording_is_kept_for_keep_days_and_goes_with_its_episode() {
        let dir = tempfile::tempdir().unwrap();
        let s = Store::open_in(&dir.path().join("state")).unwrap();
        let now = DateTime::parse_from_rfc3339("2026-12-22T08:00:00Z")
            .unwrap()
            .to_utc();
        let clip = Clip {
            samples: vec![100, -100, 200, -200],
            utterances: 1,
        };
        let (old, recent) = (now - Duration::days(31), now - Duration::days(29));
        let kept = s
            .with(|c| {
                episode(c, 1, old);
                episode(c, 2, recent);
                episode(c, 3, recent);
                save(c, EpisodeId(1), old, &clip)?;
                save(c, EpisodeId(2), recent, &clip)?;
                save(c, EpisodeId(3), recent, &clip)?;
                let swept = sweep(c, 30, now)?;
                Ok((swept, load(c, EpisodeId(1))?, load(c, EpisodeId(2))?))
            })
            .unwrap();
        assert_eq!(kept.0, 1, "only the 31-day-old recording is past keep_days");
        assert_eq!(kept.1, None);
        assert_eq!(kept.2, Some(clip.wav()), "the recent one kept whole");

        // The episode deleted: its recording goes at once or at the next sweep.
        let after = s
            .with(|c| {
                c.execute("DELETE FROM episodes WHERE id = 3", [])?;
                sweep(c, 30, now)?;
                Ok((load(c, EpisodeId(3))?, load(c, EpisodeId(2))?.is_some()))
            })
            .unwrap();
        assert_eq!(after, (None, true));
    }
}
