//! Speech probabilities (one per VAD chunk) into utterances: a start at
//! `threshold`, an end after `end_silence` below `threshold - 0.15` (the
//! hysteresis keeps a word's soft ending inside it), bursts shorter than
//! `min_speech` dropped, a run longer than `max_utterance` cut. Pure: it
//! counts chunks, it never reads a clock.

/// Chunk indices, `start..end` (speech only, the trailing silence left out).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Utterance {
    pub start: u64,
    pub end: u64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    pub threshold: f32,
    pub end_silence: u64,
    pub min_speech: u64,
    pub max_utterance: u64,
}

impl Settings {
    /// From `[voice]`, for chunks of `chunk_s` seconds.
    pub fn from_config(c: &crate::config::Voice, chunk_s: f64) -> Settings {
        let n = |s: f64| ((s / chunk_s).round() as u64).max(1);
        Settings {
            threshold: c.threshold as f32,
            end_silence: n(c.end_silence_s),
            min_speech: n(c.min_speech_s),
            max_utterance: n(c.max_utterance_s),
        }
    }
}

#[derive(Debug, Clone)]
pub struct Segmenter {
    s: Settings,
    next: u64,
    /// The current run: where it started, and its last chunk above the
    /// lower threshold.
    run: Option<(u64, u64)>,
}

impl Segmenter {
    pub fn new(s: Settings) -> Segmenter {
        Segmenter {
            s,
            next: 0,
            run: None,
        }
    }

    /// One chunk's probability; an utterance when one has just ended.
    pub fn push(&mut self, p: f32) -> Option<Utterance> {
        let i = self.next;
        self.next += 1;
        let low = self.s.threshold - 0.15;
        match self.run {
            None if p >= self.s.threshold => {
                self.run = Some((i, i));
                None
            }
            None => None,
            Some((start, _)) if p >= low => {
                self.run = Some((start, i));
                if i + 1 - start >= self.s.max_utterance {
                    self.run = None;
                    return Some(Utterance { start, end: i + 1 });
                }
                None
            }
            Some((start, last)) => {
                if i - last < self.s.end_silence {
                    return None;
                }
                self.run = None;
                (last + 1 - start >= self.s.min_speech).then_some(Utterance {
                    start,
                    end: last + 1,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg() -> Segmenter {
        Segmenter::new(Settings {
            threshold: 0.5,
            end_silence: 3,
            min_speech: 2,
            max_utterance: 10,
        })
    }

    fn feed(s: &mut Segmenter, ps: &[f32]) -> Vec<Utterance> {
        ps.iter().filter_map(|&p| s.push(p)).collect()
    }

    #[test]
    fn an_utterance_ends_after_the_silence_and_keeps_its_soft_ending() {
        let mut s = seg();
        // 0.4 is above the lower threshold: still the word.
        let got = feed(&mut s, &[0.1, 0.9, 0.95, 0.4, 0.1, 0.1, 0.1, 0.1]);
        assert_eq!(got, vec![Utterance { start: 1, end: 4 }]);
    }

    #[test]
    fn a_short_gap_does_not_split_and_a_click_is_no_speech() {
        let mut s = seg();
        let got = feed(&mut s, &[0.9, 0.9, 0.1, 0.1, 0.9, 0.9, 0.0, 0.0, 0.0]);
        assert_eq!(got, vec![Utterance { start: 0, end: 6 }]);
        let mut s = seg();
        assert!(feed(&mut s, &[0.99, 0.0, 0.0, 0.0, 0.0]).is_empty());
    }

    #[test]
    fn a_long_run_is_cut_in_pieces() {
        let mut s = seg();
        let got = feed(&mut s, &[0.9; 25]);
        assert_eq!(
            got,
            vec![
                Utterance { start: 0, end: 10 },
                Utterance { start: 10, end: 20 }
            ]
        );
    }
}
