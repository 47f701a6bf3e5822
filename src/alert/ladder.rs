//! The escalation ladder (`[[alerts.ladder]]`): who is told, in order,
//! each step waiting for an acknowledgement before the next, the last
//! step sent again every `ladder_repeat_s` until someone acknowledges or
//! the episode is resolved. Pure schedule here, and the outbox's ladder
//! queries; the task that climbs is `alert::climb`.
//!
//! Every message the ladder sends is an outbox row of its own (its own id,
//! body and targets), delivered by the sender like any alert: retried with
//! backoff, the same `webhook-id` on every attempt. Step 1 is the alert as
//! it always was (`nuni-ep<N>`); the next steps are `nuni-ep<N>-s2`, …,
//! the repeats `nuni-ep<N>-r1`, …, the acknowledgement notice
//! `nuni-ep<N>-ack` and the resolution `nuni-ep<N>-resolved`. Sending a
//! message and moving the ladder on is one transaction, so a process
//! killed at any moment neither skips a step nor sends one twice (beyond
//! the sender's at-least-once, with the same id).

use super::{Outbox, from_ms, ms};
use crate::store::StoreError;
use chrono::{DateTime, Utc};
use rusqlite::{OptionalExtension, params};
use serde_json::{Value, json};
use std::time::Duration;

#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub targets: Vec<String>,
    pub ack_within: Duration,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Ladder {
    pub steps: Vec<Step>,
    pub repeat: Duration,
}

impl Ladder {
    /// `None` without `[[alerts.ladder]]`: one alert to every target.
    pub fn from_config(a: &crate::config::Alerts) -> Option<Ladder> {
        (!a.ladder.is_empty()).then(|| Ladder {
            steps: a
                .ladder
                .iter()
                .map(|s| Step {
                    targets: s.targets.clone(),
                    ack_within: Duration::from_secs_f64(s.ack_within_s),
                })
                .collect(),
            repeat: Duration::from_secs_f64(a.ladder_repeat_s),
        })
    }

    fn step(&self, n: u32) -> &Step {
        let i = (n.max(1) as usize - 1).min(self.steps.len() - 1);
        &self.steps[i]
    }

    /// How long after the `sent`-th message the next one is due.
    pub fn wait_after(&self, sent: u32) -> Duration {
        if (sent as usize) <= self.steps.len() {
            self.step(sent).ack_within
        } else {
            self.repeat
        }
    }

    /// The `n`-th message (1-based): its id and its targets.
    pub fn message(&self, alert_id: &str, n: u32) -> (String, Vec<String>) {
        let len = self.steps.len() as u32;
        let id = match n {
            0 | 1 => alert_id.to_owned(),
            n if n <= len => format!("{alert_id}-s{n}"),
            n => format!("{alert_id}-r{}", n - len),
        };
        (id, self.step(n).targets.clone())
    }

    /// Everyone the first `sent` messages went to, each once, in order.
    pub fn reached(&self, sent: u32) -> Vec<String> {
        let mut all: Vec<String> = Vec::new();
        for s in self.steps.iter().take(sent as usize) {
            for t in &s.targets {
                if !all.contains(t) {
                    all.push(t.clone());
                }
            }
        }
        all
    }
}

/// The alert a message belongs to: `nuni-ep5-s2` → `nuni-ep5`.
pub fn alert_of(message_id: &str) -> &str {
    match message_id.rsplit_once('-') {
        Some((base, tail))
            if base.contains("-ep")
                && (tail == "ack"
                    || tail == "resolved"
                    || (tail.len() > 1
                        && (tail.starts_with('s') || tail.starts_with('r'))
                        && tail[1..].bytes().all(|b| b.is_ascii_digit()))) =>
        {
            base
        }
        _ => message_id,
    }
}

/// A step's body: the alert's, with the step (and the repeat) said.
pub fn step_body(alert_body: &str, n: u32, steps: usize) -> String {
    let mut v: Value = serde_json::from_str(alert_body).unwrap_or_default();
    if let Some(d) = v.get_mut("data").and_then(Value::as_object_mut) {
        d.insert("step".into(), json!(n.min(steps as u32)));
        if n as usize > steps {
            d.insert("repeat".into(), json!(n as usize - steps));
        }
    }
    v.to_string()
}

/// "Anna is on the way." (the notice to everyone reached, and what the
/// person hears), or the resolution, as a message body.
pub fn notice_body(
    kind: &str,
    alert_body: &str,
    text: &str,
    by: Option<&str>,
    at: DateTime<Utc>,
) -> String {
    let a: Value = serde_json::from_str(alert_body).unwrap_or_default();
    let d = &a["data"];
    json!({
        "type": format!("nuni.alert.{kind}"),
        "timestamp": at,
        "data": {
            "alert_id": d["alert_id"],
            "episode_id": d["episode_id"],
            "message": text,
            "acknowledged_by": by,
            "at": at,
            "device": d["device"],
            "room": d["room"],
        }
    })
    .to_string()
}

/// Where one alert is on its ladder, as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct Climb {
    pub alert_id: String,
    pub episode: u64,
    /// Messages sent: 1 after the alert itself.
    pub sent: u32,
    /// How long it has waited since the last message: stored monotonic
    /// time plus the wall time since it was stored.
    pub waited: Duration,
    /// The alert's own body (the steps repeat it).
    pub body: String,
}

/// Who acknowledged, as stored.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Acked {
    pub by: String,
    pub via: String,
    pub at: DateTime<Utc>,
}

/// What an acknowledgement came to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AckOutcome {
    /// Taken: the ladder stops; these were reached and are told.
    Taken { reached: Vec<String> },
    /// Someone acknowledged it before.
    Already(Acked),
    /// No such alert climbing (over, or never had a ladder).
    NotClimbing,
    /// This callback id was seen before.
    Replayed,
}

fn insert_message(
    tx: &rusqlite::Transaction<'_>,
    id: &str,
    episode: i64,
    body: &str,
    targets: &[String],
    now: i64,
) -> rusqlite::Result<()> {
    let n = tx.execute(
        "INSERT INTO alerts (id, episode_id, created_ms, decided_ms, body) VALUES (?1, ?2, ?3, ?3, ?4)
         ON CONFLICT (id) DO NOTHING",
        params![id, episode, now, body],
    )?;
    if n == 1 {
        for t in targets {
            tx.execute(
                "INSERT INTO deliveries (alert_id, target, state, next_ms) VALUES (?1, ?2, 'pending', ?3)",
                params![id, t, now],
            )?;
        }
    }
    Ok(())
}

impl Outbox {
    /// Puts a committed alert on its ladder (its first message, the alert
    /// itself, is sent).
    pub(super) fn start_climb(
        tx: &rusqlite::Transaction<'_>,
        alert_id: &str,
        episode: i64,
        now: i64,
    ) -> rusqlite::Result<()> {
        tx.execute(
            "INSERT INTO ladders (alert_id, episode_id, sent, waited_ms, waited_at_ms, state)
             VALUES (?1, ?2, 1, 0, ?3, 'climbing') ON CONFLICT (alert_id) DO NOTHING",
            params![alert_id, episode, now],
        )?;
        Ok(())
    }

    /// Every alert still climbing.
    pub fn climbing(&self, now: DateTime<Utc>) -> Result<Vec<Climb>, StoreError> {
        let now = ms(now);
        self.store.with(move |c| {
            let mut st = c.prepare(
                "SELECT l.alert_id, l.episode_id, l.sent, l.waited_ms, l.waited_at_ms, a.body
                 FROM ladders l JOIN alerts a ON a.id = l.alert_id
                 WHERE l.state = 'climbing' ORDER BY a.created_ms",
            )?;
            let rows = st.query_map([], |r| {
                let since = now.saturating_sub(r.get::<_, i64>(4)?).max(0);
                let stored = r.get::<_, i64>(3)?.max(0);
                Ok(Climb {
                    alert_id: r.get(0)?,
                    episode: r.get::<_, i64>(1)? as u64,
                    sent: r.get(2)?,
                    waited: Duration::from_millis(stored.saturating_add(since) as u64),
                    body: r.get(5)?,
                })
            })?;
            rows.collect()
        })
    }

    /// Sends the ladder's next message and moves it on, in one transaction.
    pub fn climb(
        &self,
        ladder: &Ladder,
        alert_id: &str,
        now: DateTime<Utc>,
    ) -> Result<Option<(u32, String, Vec<String>)>, StoreError> {
        let (ladder, alert_id, now) = (ladder.clone(), alert_id.to_owned(), ms(now));
        let r = self.store.with(move |c| {
            let tx = c.transaction()?;
            let row: Option<(u32, i64, String)> = tx
                .query_row(
                    "SELECT l.sent, l.episode_id, a.body FROM ladders l JOIN alerts a ON a.id = l.alert_id
                     WHERE l.alert_id = ?1 AND l.state = 'climbing'",
                    [&alert_id],
                    |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
                )
                .optional()?;
            let Some((sent, episode, body)) = row else {
                return Ok(None);
            };
            let n = sent.saturating_add(1);
            let (id, targets) = ladder.message(&alert_id, n);
            let body = step_body(&body, n, ladder.steps.len());
            insert_message(&tx, &id, episode, &body, &targets, now)?;
            tx.execute(
                "UPDATE ladders SET sent = ?2, waited_ms = 0, waited_at_ms = ?3 WHERE alert_id = ?1",
                params![alert_id, n, now],
            )?;
            tx.commit()?;
            Ok(Some((n, id, targets)))
        });
        self.store.wrote(&r);
        r
    }

    /// Stores how long each climbing alert has waited (at shutdown), so the
    /// next run resumes the wait where it was.
    pub fn store_waits(
        &self,
        waits: Vec<(String, Duration)>,
        now: DateTime<Utc>,
    ) -> Result<(), StoreError> {
        let now = ms(now);
        self.store.with(move |c| {
            let tx = c.transaction()?;
            for (a, w) in &waits {
                tx.execute(
                    "UPDATE ladders SET waited_ms = ?2, waited_at_ms = ?3 WHERE alert_id = ?1 AND state = 'climbing'",
                    params![a, i64::try_from(w.as_millis()).unwrap_or(i64::MAX), now],
                )?;
            }
            tx.commit()
        })
    }

    /// An acknowledgement of `alert_id` (or of the alert climbing now):
    /// the ladder stops and everyone reached is sent `text`. A callback's
    /// `id` is taken once only.
    pub fn acknowledge(
        &self,
        ladder: &Ladder,
        alert_id: Option<&str>,
        ack: &Acked,
        callback_id: Option<&str>,
        text: &str,
    ) -> Result<AckOutcome, StoreError> {
        let (ladder, ack, text) = (ladder.clone(), ack.clone(), text.to_owned());
        let (alert_id, callback_id) = (alert_id.map(str::to_owned), callback_id.map(str::to_owned));
        let r = self.store.with(move |c| {
            let tx = c.transaction()?;
            if let Some(id) = &callback_id {
                let seen: Option<String> = tx
                    .query_row("SELECT id FROM acks WHERE id = ?1", [id], |r| r.get(0))
                    .optional()?;
                if seen.is_some() {
                    return Ok(AckOutcome::Replayed);
                }
            }
            let row: Option<AckRow> = tx
                .query_row(
                    "SELECT l.alert_id, l.episode_id, l.sent, l.state, l.acked_by, l.acked_via, l.acked_at_ms, a.body
                     FROM ladders l JOIN alerts a ON a.id = l.alert_id
                     WHERE (?1 IS NULL AND l.state = 'climbing') OR l.alert_id = ?1
                     ORDER BY a.created_ms DESC LIMIT 1",
                    [&alert_id],
                    |r| {
                        let acked = match (r.get(4)?, r.get(5)?, r.get::<_, Option<i64>>(6)?) {
                            (Some(by), Some(via), Some(at)) => Some(Acked { by, via, at: from_ms(at) }),
                            _ => None,
                        };
                        Ok(AckRow {
                            id: r.get(0)?,
                            episode: r.get(1)?,
                            sent: r.get(2)?,
                            climbing: r.get::<_, String>(3)? == "climbing",
                            acked,
                            body: r.get(7)?,
                        })
                    },
                )
                .optional()?;
            let Some(AckRow { id, episode, sent, climbing, acked, body }) = row else {
                return Ok(AckOutcome::NotClimbing);
            };
            if let Some(a) = acked {
                return Ok(AckOutcome::Already(a));
            }
            if !climbing {
                return Ok(AckOutcome::NotClimbing);
            }
            let now = ms(ack.at);
            if let Some(cid) = &callback_id {
                tx.execute(
                    "INSERT INTO acks (id, alert_id, by, via, at_ms) VALUES (?1, ?2, ?3, ?4, ?5)",
                    params![cid, id, ack.by, ack.via, now],
                )?;
            }
            tx.execute(
                "UPDATE ladders SET state = 'acknowledged', acked_by = ?2, acked_via = ?3, acked_at_ms = ?4, closed_ms = ?4
                 WHERE alert_id = ?1",
                params![id, ack.by, ack.via, now],
            )?;
            let reached = ladder.reached(sent);
            let notice = notice_body("acknowledged", &body, &text, Some(&ack.by), ack.at);
            insert_message(&tx, &format!("{id}-ack"), episode, &notice, &reached, now)?;
            tx.commit()?;
            Ok(AckOutcome::Taken { reached })
        });
        self.store.wrote(&r);
        r
    }

    /// The episode is over without an acknowledgement (the person
    /// answered, or it ended): the ladder stops and everyone reached is
    /// sent `text`. `None` when no ladder climbs for it.
    pub fn resolve(
        &self,
        ladder: &Ladder,
        episode: u64,
        why: &str,
        text: &str,
        now: DateTime<Utc>,
    ) -> Result<Option<(String, Vec<String>)>, StoreError> {
        let (ladder, why, text) = (ladder.clone(), why.to_owned(), text.to_owned());
        let r = self.store.with(move |c| {
            let tx = c.transaction()?;
            let row: Option<(String, u32, String)> = tx
                .query_row(
                    "SELECT l.alert_id, l.sent, a.body FROM ladders l JOIN alerts a ON a.id = l.alert_id
                     WHERE l.episode_id = ?1 AND l.state = 'climbing'",
                    [episode as i64],
                    |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
                )
                .optional()?;
            let Some((id, sent, body)) = row else {
                return Ok(None);
            };
            tx.execute(
                "UPDATE ladders SET state = 'resolved', closed_ms = ?2, closed_why = ?3 WHERE alert_id = ?1",
                params![id, ms(now), why],
            )?;
            let reached = ladder.reached(sent);
            let notice = notice_body("resolved", &body, &text, None, now);
            insert_message(&tx, &format!("{id}-resolved"), episode as i64, &notice, &reached, ms(now))?;
            tx.commit()?;
            Ok(Some((id, reached)))
        });
        self.store.wrote(&r);
        r
    }

    /// This device's key for acknowledgement tokens (ntfy's button): made
    /// once, at random, and kept in the database.
    pub fn ack_key(&self) -> Result<Vec<u8>, StoreError> {
        use base64::Engine as _;
        let b64 = base64::engine::general_purpose::STANDARD;
        let mut fresh = vec![0u8; 32];
        // Without the system's randomness no key is made: a predictable
        // one would let anyone acknowledge.
        getrandom::fill(&mut fresh).map_err(|e| {
            StoreError::Key(format!("no randomness for the acknowledgement key: {e}"))
        })?;
        let fresh = b64.encode(fresh);
        let r = self.store.with(move |c| {
            c.execute(
                "INSERT INTO meta (key, value) VALUES ('ack_key', ?1) ON CONFLICT (key) DO NOTHING",
                [&fresh],
            )?;
            c.query_row("SELECT value FROM meta WHERE key = 'ack_key'", [], |r| {
                r.get::<_, String>(0)
            })
        });
        self.store.wrote(&r);
        let stored = r?;
        b64.decode(stored.as_bytes())
            .map_err(|e| StoreError::Key(format!("the stored acknowledgement key is damaged: {e}")))
    }

    /// The Pushover receipts of every message of the alerts climbing:
    /// (the alert, the target, the receipt).
    pub fn receipts(&self) -> Result<Vec<(String, String, String)>, StoreError> {
        self.store.with(|c| {
            let mut st = c.prepare(
                "SELECT l.alert_id, d.target, d.receipt
                 FROM ladders l JOIN alerts a ON a.episode_id = l.episode_id
                 JOIN deliveries d ON d.alert_id = a.id
                 WHERE l.state = 'climbing' AND d.receipt IS NOT NULL",
            )?;
            let rows = st.query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))?;
            rows.collect()
        })
    }

    /// The Pushover receipts of every message of `alert_id`'s episode
    /// (to cancel their repeats): (the target, the receipt).
    pub fn receipts_of(&self, alert_id: &str) -> Result<Vec<(String, String)>, StoreError> {
        let id = alert_id.to_owned();
        self.store.with(move |c| {
            let mut st = c.prepare(
                "SELECT d.target, d.receipt FROM alerts a JOIN deliveries d ON d.alert_id = a.id
                 WHERE a.episode_id = (SELECT episode_id FROM ladders WHERE alert_id = ?1)
                   AND d.receipt IS NOT NULL",
            )?;
            let rows = st.query_map([id], |r| Ok((r.get(0)?, r.get(1)?)))?;
            rows.collect()
        })
    }

    /// The ladder's record of an alert, for `nuni alerts`.
    pub fn ladder_of(&self, alert_id: &str) -> Result<Option<LadderStatus>, StoreError> {
        let id = alert_id.to_owned();
        self.store.with(move |c| {
            c.query_row(
                "SELECT sent, state, acked_by, acked_via, acked_at_ms, closed_why FROM ladders WHERE alert_id = ?1",
                [id],
                |r| {
                    let acked = match (r.get::<_, Option<String>>(2)?, r.get::<_, Option<String>>(3)?, r.get::<_, Option<i64>>(4)?) {
                        (Some(by), Some(via), Some(at)) => Some(Acked { by, via, at: from_ms(at) }),
                        _ => None,
                    };
                    Ok(LadderStatus {
                        sent: r.get(0)?,
                        state: r.get(1)?,
                        acknowledged: acked,
                        closed_why: r.get(5)?,
                    })
                },
            )
            .optional()
        })
    }
}

/// A ladder as an acknowledgement finds it.
struct AckRow {
    id: String,
    episode: i64,
    sent: u32,
    climbing: bool,
    acked: Option<Acked>,
    body: String,
}

/// An alert's ladder as `nuni alerts` shows it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LadderStatus {
    pub sent: u32,
    pub state: String,
    pub acknowledged: Option<Acked>,
    pub closed_why: Option<String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ladder() -> Ladder {
        let step = |t: &[&str], s: u64| Step {
            targets: t.iter().map(|x| x.to_string()).collect(),
            ack_within: Duration::from_secs(s),
        };
        Ladder {
            steps: vec![
                step(&["anna"], 120),
                step(&["ben"], 180),
                step(&["anna", "ben"], 300),
            ],
            repeat: Duration::from_secs(600),
        }
    }

    #[test]
    fn steps_then_the_last_step_again_each_with_its_own_id_and_wait() {
        let l = ladder();
        assert_eq!(
            l.message("nuni-ep5", 1),
            ("nuni-ep5".into(), vec!["anna".into()])
        );
        assert_eq!(
            l.message("nuni-ep5", 2),
            ("nuni-ep5-s2".into(), vec!["ben".into()])
        );
        assert_eq!(l.message("nuni-ep5", 3).0, "nuni-ep5-s3");
        assert_eq!(
            l.message("nuni-ep5", 4),
            ("nuni-ep5-r1".into(), vec!["anna".into(), "ben".into()])
        );
        assert_eq!(l.message("nuni-ep5", 6).0, "nuni-ep5-r3");
        let waits: Vec<u64> = (1..=5).map(|n| l.wait_after(n).as_secs()).collect();
        assert_eq!(waits, [120, 180, 300, 600, 600]);
        assert_eq!(l.reached(1), ["anna"]);
        assert_eq!(l.reached(9), ["anna", "ben"]);
        for id in [
            "nuni-ep5",
            "nuni-ep5-s2",
            "nuni-ep5-r12",
            "nuni-ep5-ack",
            "nuni-ep5-resolved",
        ] {
            assert_eq!(alert_of(id), "nuni-ep5", "{id}");
        }
        assert_eq!(alert_of("nuni-ep5-sx"), "nuni-ep5-sx");
    }

    #[test]
    fn a_step_and_a_notice_say_what_they_are() {
        let body = r#"{"type":"nuni.alert.unresolved_distress","data":{"alert_id":"nuni-ep5","episode_id":5,"room":"bedroom","device":"nuni"}}"#;
        let v: Value = serde_json::from_str(&step_body(body, 4, 3)).unwrap();
        assert_eq!(v["data"]["step"], 3);
        assert_eq!(v["data"]["repeat"], 1);
        assert_eq!(v["type"], "nuni.alert.unresolved_distress");
        let at = DateTime::from_timestamp(1_800_000_000, 0).unwrap();
        let n: Value = serde_json::from_str(&notice_body(
            "acknowledged",
            body,
            "Anna is on the way.",
            Some("Anna"),
            at,
        ))
        .unwrap();
        assert_eq!(n["type"], "nuni.alert.acknowledged");
        assert_eq!(n["data"]["alert_id"], "nuni-ep5");
        assert_eq!(n["data"]["acknowledged_by"], "Anna");
        assert_eq!(n["data"]["room"], "bedroom");
    }
    #[test]
    fn an_acknowledgement_is_taken_once_a_replay_refused_and_the_ladder_stops() {
        use crate::controller::{Alert, EpisodeId};
        use crate::cue::{CuePath, DistressCue};
        let dir = tempfile::tempdir().unwrap();
        let ob = Outbox::new(crate::store::Store::open_in(dir.path()).unwrap());
        let at = DateTime::from_timestamp(1_800_000_000, 0).unwrap();
        let alert = Alert {
            alert_id: "nuni-ep5".into(),
            episode_id: EpisodeId(5),
            label: Alert::LABEL.into(),
            cue: DistressCue::PossibleCollapse,
            path: CuePath::Pose,
            cue_at: at,
            alert_at: at,
            prompts: Vec::new(),
            reason: Default::default(),
            voice: None,
        };
        let body = super::super::body(&alert, "nuni", "bedroom");
        assert!(
            ob.commit_on(&alert, &body, &["anna".into()], at, true)
                .unwrap()
        );
        let l = ladder();
        assert_eq!(ob.climbing(at).unwrap()[0].sent, 1);
        let later = at + chrono::Duration::seconds(120);
        assert_eq!(
            ob.climb(&l, "nuni-ep5", later).unwrap(),
            Some((2, "nuni-ep5-s2".into(), vec!["ben".into()]))
        );
        let waited = ob.climbing(later + chrono::Duration::seconds(7)).unwrap();
        assert_eq!(
            waited[0].waited,
            Duration::from_secs(7),
            "counted from the step"
        );
        let ack = Acked {
            by: "Ben".into(),
            via: "ben".into(),
            at: later,
        };
        let taken = ob
            .acknowledge(
                &l,
                Some("nuni-ep5"),
                &ack,
                Some("cb-1"),
                "Ben is on the way.",
            )
            .unwrap();
        assert_eq!(
            taken,
            AckOutcome::Taken {
                reached: vec!["anna".into(), "ben".into()]
            }
        );
        let again = ob
            .acknowledge(&l, Some("nuni-ep5"), &ack, Some("cb-1"), "x")
            .unwrap();
        assert_eq!(again, AckOutcome::Replayed);
        let other = Acked {
            by: "Anna".into(),
            ..ack.clone()
        };
        match ob
            .acknowledge(&l, Some("nuni-ep5"), &other, Some("cb-2"), "x")
            .unwrap()
        {
            AckOutcome::Already(a) => assert_eq!(a.by, "Ben"),
            o => panic!("{o:?}"),
        }
        assert!(ob.climbing(later).unwrap().is_empty());
        assert_eq!(
            ob.climb(&l, "nuni-ep5", later).unwrap(),
            None,
            "no step after the acknowledgement"
        );
        assert_eq!(ob.resolve(&l, 5, "ended", "x", later).unwrap(), None);
        let status = ob.ladder_of("nuni-ep5").unwrap().unwrap();
        assert_eq!(status.acknowledged.unwrap().by, "Ben");
        let unknown = ob
            .acknowledge(&l, Some("nuni-ep9"), &ack, None, "x")
            .unwrap();
        assert_eq!(unknown, AckOutcome::NotClimbing);
    }
}
