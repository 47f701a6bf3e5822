//! Following the one person Nuni looks after.
//!
//! The main person is whoever was followed last; frame to frame they are
//! matched by box overlap (IoU), with a nearest-centre fallback when only
//! one person is in view (a fall changes the box shape quickly). A second
//! person walking in (a caregiver) does not take over; a brief occlusion
//! keeps the identity; someone absent long enough is reported gone.

use super::pose::{Person, iou};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerConfig {
    /// Overlap needed to call a detection the same person.
    pub min_iou: f32,
    /// Detections below this score are not people.
    pub min_score: f32,
    /// Seconds the main person may be unseen (occluded) and keep their id.
    pub lost_after_s: f64,
    /// Seconds without the main person before `Absent`.
    pub absent_after_s: f64,
    /// Frames a new person must be seen before `Present`.
    pub present_after_frames: u32,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            min_iou: 0.3,
            min_score: 0.5,
            lost_after_s: 1.5,
            absent_after_s: 3.0,
            present_after_frames: 3,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Presence {
    Present,
    Absent,
}

#[derive(Debug, Clone)]
struct Track {
    id: u64,
    bbox: [f32; 4],
    last_seen: f64,
    hits: u32,
}

#[derive(Debug, Clone, Default)]
pub struct Observation {
    /// The main person's track id and pose, if seen in this frame.
    pub main: Option<(u64, Person)>,
    /// A presence change to tell the controller.
    pub presence: Option<Presence>,
    /// The main identity changed: per-person histories must restart.
    pub new_identity: bool,
    /// The boxes of everyone else in view (for company).
    pub others: Vec<[f32; 4]>,
}

#[derive(Debug, Clone)]
pub struct Tracker {
    cfg: TrackerConfig,
    main: Option<Track>,
    next_id: u64,
    present: bool,
    /// When the main person (whoever it was) was last seen.
    last_seen: Option<f64>,
}

impl Tracker {
    pub fn new(cfg: TrackerConfig) -> Tracker {
        Tracker {
            cfg,
            main: None,
            next_id: 1,
            present: false,
            last_seen: None,
        }
    }

    pub fn update(&mut self, t: f64, persons: &[Person]) -> Observation {
        let people: Vec<&Person> = persons
            .iter()
            .filter(|p| p.score >= self.cfg.min_score)
            .collect();
        let mut out = Observation::default();
        let mut matched: Option<&Person> = None;
        if let Some(m) = &self.main {
            let best = people
                .iter()
                .map(|p| (iou(&m.bbox, &p.bbox), *p))
                .max_by(|a, b| a.0.total_cmp(&b.0));
            matched = match best {
                Some((o, p)) if o >= self.cfg.min_iou => Some(p),
                // Alone in view and recently seen: a fast change of shape
                // (a fall) must not lose the person.
                _ if people.len() == 1
                    && t - m.last_seen <= self.cfg.lost_after_s
                    && near(&m.bbox, &people[0].bbox) =>
                {
                    Some(people[0])
                }
                _ => None,
            };
            if matched.is_none() && t - m.last_seen > self.cfg.lost_after_s {
                self.main = None;
            }
        }
        if self.main.is_none() {
            // Whoever is largest in view: the person nearest the camera,
            // which on a nightstand is the person in bed.
            matched = people
                .iter()
                .copied()
                .max_by(|a, b| a.area().total_cmp(&b.area()));
            if let Some(p) = matched {
                self.main = Some(Track {
                    id: self.next_id,
                    bbox: p.bbox,
                    last_seen: t,
                    hits: 0,
                });
                self.next_id += 1;
                out.new_identity = true;
            }
        }
        if let (Some(m), Some(p)) = (self.main.as_mut(), matched) {
            m.bbox = p.bbox;
            m.last_seen = t;
            m.hits += 1;
            if !self.present && m.hits >= self.cfg.present_after_frames {
                self.present = true;
                out.presence = Some(Presence::Present);
            }
            out.main = Some((m.id, p.clone()));
            self.last_seen = Some(t);
        }
        out.others = people
            .iter()
            .filter(|p| !matched.is_some_and(|m| std::ptr::eq(**p, m)))
            .map(|p| p.bbox)
            .collect();
        if self.present
            && out.main.is_none()
            && self
                .last_seen
                .is_none_or(|s| t - s > self.cfg.absent_after_s)
        {
            self.present = false;
            out.presence = Some(Presence::Absent);
        }
        out
    }
}

/// Centres within one box size of each other.
fn near(a: &[f32; 4], b: &[f32; 4]) -> bool {
    let c = |x: &[f32; 4]| ((x[0] + x[2]) / 2.0, (x[1] + x[3]) / 2.0);
    let ((ax, ay), (bx, by)) = (c(a), c(b));
    let size = (a[2] - a[0]).max(a[3] - a[1]).max(1.0);
    ((ax - bx).powi(2) + (ay - by).powi(2)).sqrt() <= size
}

#[cfg(test)]
mod tests {
    use super::*;

    fn person(x: f32, y: f32, w: f32, h: f32) -> Person {
        Person {
            bbox: [x, y, x + w, y + h],
            score: 0.9,
            keypoints: vec![[0.0, 0.0, 0.0]; 17],
        }
    }

    #[test]
    fn presence_needs_a_few_frames_and_absence_a_grace_period() {
        let mut t = Tracker::new(TrackerConfig::default());
        let p = person(100.0, 50.0, 80.0, 200.0);
        assert_eq!(t.update(0.0, std::slice::from_ref(&p)).presence, None);
        assert_eq!(t.update(0.1, std::slice::from_ref(&p)).presence, None);
        assert_eq!(
            t.update(0.2, std::slice::from_ref(&p)).presence,
            Some(Presence::Present)
        );
        // A brief occlusion: same identity, no absence.
        assert_eq!(t.update(1.0, &[]).presence, None);
        let o = t.update(1.2, std::slice::from_ref(&p));
        assert_eq!((o.main.unwrap().0, o.new_identity), (1, false));
        // Gone for good.
        assert_eq!(t.update(3.0, &[]).presence, None);
        assert_eq!(t.update(4.5, &[]).presence, Some(Presence::Absent));
        assert_eq!(t.update(9.0, &[]).presence, None);
    }

    #[test]
    fn a_caregiver_walking_in_does_not_take_over() {
        let mut t = Tracker::new(TrackerConfig::default());
        let resident = person(300.0, 100.0, 100.0, 220.0);
        for i in 0..5 {
            t.update(i as f64 * 0.1, std::slice::from_ref(&resident));
        }
        // A larger person (nearer the camera) enters beside them.
        let caregiver = person(20.0, 20.0, 200.0, 330.0);
        for i in 5..20 {
            let o = t.update(i as f64 * 0.1, &[caregiver.clone(), resident.clone()]);
            let (id, p) = o.main.unwrap();
            assert_eq!((id, p.bbox), (1, resident.bbox));
            assert_eq!(o.others, vec![caregiver.bbox]);
        }
    }

    #[test]
    fn a_fall_keeps_the_identity_although_the_box_changes_shape() {
        let mut t = Tracker::new(TrackerConfig::default());
        t.update(0.0, &[person(300.0, 60.0, 80.0, 240.0)]);
        // Standing box to lying box in one step: IoU is small.
        let o = t.update(0.2, &[person(240.0, 230.0, 240.0, 80.0)]);
        assert_eq!((o.main.unwrap().0, o.new_identity), (1, false));
    }

    #[test]
    fn low_scores_are_not_people() {
        let mut t = Tracker::new(TrackerConfig::default());
        let mut p = person(0.0, 0.0, 50.0, 100.0);
        p.score = 0.2;
        assert!(t.update(0.0, &[p]).main.is_none());
    }
}
