//! The recordings of an episode's answer windows, in memory while the
//! episode runs: what the alert carries (so a caregiver hears "I can't
//! get up", or the silence, for themselves) and what is kept with the
//! episode. Dropped when the episode ends.

use crate::controller::EpisodeId;
use std::collections::{HashMap, VecDeque};
use std::sync::Mutex;

use super::RATE;

/// The most window audio held per episode (the clip is cut from it).
const WINDOW_MAX_S: usize = 30;
/// Silence between utterances in a clip, and around each.
const GAP_S: f64 = 0.3;
/// The utterances an episode keeps in memory, newest first (the longest
/// clip, `voice.clip_max_s`, is 30 s).
const UTTERANCES_MAX_S: usize = 30;
/// Audio kept around each utterance as the voice-activity model cut it,
/// for the recogniser and the recording: the model finds a short shouted
/// word late and loses it early, and a recogniser given only what it found
/// hears a fragment (with 0.25 s, real shouted "Help!"s were heard as
/// "you" and "shh": benches/voice_set on scripts/voice-answers-set).
pub const PAD_S: f64 = 0.5;

/// A piece of 8 kHz mono audio.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Clip {
    pub samples: Vec<i16>,
    /// The utterances it holds (0: the room's sound, nothing was said).
    pub utterances: usize,
}

impl Clip {
    pub fn seconds(&self) -> f64 {
        self.samples.len() as f64 / f64::from(RATE)
    }

    /// As a 16-bit PCM WAV file.
    pub fn wav(&self) -> Vec<u8> {
        wav(&self.samples, RATE)
    }
}

/// 16-bit mono PCM WAV bytes.
pub fn wav(samples: &[i16], rate: u32) -> Vec<u8> {
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: rate,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut out = std::io::Cursor::new(Vec::with_capacity(44 + samples.len() * 2));
    // Writing into memory cannot fail but for sizes past 4 GiB.
    if let Ok(mut w) = hound::WavWriter::new(&mut out, spec) {
        for s in samples {
            let _ = w.write_sample(*s);
        }
        let _ = w.finalize();
    }
    out.into_inner()
}

/// Twice the rate (8 → 16 kHz, for a recogniser built for 16 kHz): zeros
/// between the samples, then a windowed-sinc low-pass at the old Nyquist.
pub fn upsample2(x: &[i16]) -> Vec<i16> {
    const HALF: isize = 16;
    let taps: Vec<f64> = (-HALF..=HALF)
        .map(|k| {
            let t = k as f64 / 2.0;
            let sinc = if k == 0 {
                1.0
            } else {
                (std::f64::consts::PI * t).sin() / (std::f64::consts::PI * t)
            };
            let w = 0.54 + 0.46 * (std::f64::consts::PI * k as f64 / HALF as f64).cos();
            sinc * w
        })
        .collect();
    let n = x.len() * 2;
    (0..n as isize)
        .map(|i| {
            let mut acc = 0.0;
            for (j, tap) in taps.iter().enumerate() {
                let k = i - HALF + j as isize;
                if k >= 0 && k % 2 == 0 && ((k / 2) as usize) < x.len() {
                    acc += tap * f64::from(x[(k / 2) as usize]);
                }
            }
            acc.round().clamp(-32768.0, 32767.0) as i16
        })
        .collect()
}

#[derive(Debug, Default)]
struct EpisodeAudio {
    window: VecDeque<i16>,
    utterances: Vec<Vec<i16>>,
}

/// Every running episode's recordings.
#[derive(Debug, Default)]
pub struct Recordings {
    episodes: Mutex<HashMap<EpisodeId, EpisodeAudio>>,
}

impl Recordings {
    /// Audio listened to in a window.
    pub fn listened(&self, ep: EpisodeId, samples: &[i16]) {
        let Ok(mut all) = self.episodes.lock() else {
            return;
        };
        let a = all.entry(ep).or_default();
        a.window.extend(samples);
        let max = WINDOW_MAX_S * RATE as usize;
        if a.window.len() > max {
            let extra = a.window.len() - max;
            a.window.drain(..extra);
        }
    }

    /// One utterance (padded with the sound around it).
    pub fn utterance(&self, ep: EpisodeId, samples: Vec<i16>) {
        if let Ok(mut all) = self.episodes.lock() {
            let u = &mut all.entry(ep).or_default().utterances;
            u.push(samples);
            // A television talking through a long episode: only the newest
            // can be in a clip (`voice.clip_max_s`, 30 s at most).
            let keep = UTTERANCES_MAX_S * RATE as usize;
            while u.len() > 1 && u.iter().skip(1).map(Vec::len).sum::<usize>() >= keep {
                u.remove(0);
            }
        }
    }

    /// What the alert carries: the utterances (a little silence between
    /// them), or the last of the windows' sound when nothing was said; at
    /// most `max_s` seconds, the newest (what was said last is what the
    /// person says now).
    pub fn clip(&self, ep: EpisodeId, max_s: f64) -> Option<Clip> {
        let all = self.episodes.lock().ok()?;
        let a = all.get(&ep)?;
        let max = (max_s * f64::from(RATE)) as usize;
        let gap = vec![0i16; (GAP_S * f64::from(RATE)) as usize];
        let samples: Vec<i16> = if a.utterances.is_empty() {
            let skip = a.window.len().saturating_sub(max);
            a.window.iter().skip(skip).copied().collect()
        } else {
            let mut s = Vec::new();
            for (i, u) in a.utterances.iter().enumerate() {
                if i > 0 {
                    s.extend_from_slice(&gap);
                }
                s.extend_from_slice(u);
            }
            let skip = s.len().saturating_sub(max);
            s.drain(..skip);
            s
        };
        // The utterances the clip holds, whole or their end.
        let mut utterances = 0;
        let mut from_end = 0;
        for u in a.utterances.iter().rev() {
            if from_end >= samples.len() {
                break;
            }
            utterances += 1;
            from_end += u.len() + gap.len();
        }
        (!samples.is_empty()).then_some(Clip {
            samples,
            utterances,
        })
    }

    /// The episode is over: its audio goes (what is kept was stored).
    pub fn forget(&self, ep: EpisodeId) {
        if let Ok(mut all) = self.episodes.lock() {
            all.remove(&ep);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clip_is_the_utterances_or_else_the_last_of_the_room() {
        let r = Recordings::default();
        let ep = EpisodeId(7);
        assert!(r.clip(ep, 10.0).is_none());
        r.listened(ep, &vec![5; 8000 * 12]);
        let room = r.clip(ep, 10.0).unwrap();
        assert_eq!((room.samples.len(), room.utterances), (80_000, 0));
        r.utterance(ep, vec![1; 100]);
        r.utterance(ep, vec![2; 100]);
        let c = r.clip(ep, 10.0).unwrap();
        assert_eq!(c.utterances, 2);
        assert_eq!(c.samples.len(), 100 + 2400 + 100);
        assert_eq!((c.samples[0], c.samples[150], c.samples[2599]), (1, 0, 2));
        // Past max_s: the newest; what went before cut at its start (here
        // the first utterance and the gap after it but 50 samples).
        r.utterance(ep, vec![3; 77_450]);
        let c = r.clip(ep, 10.0).unwrap();
        assert_eq!((c.samples.len(), c.utterances), (80_000, 2));
        assert_eq!(
            (
                c.samples[49],
                c.samples[50],
                c.samples[149],
                c.samples[79_999]
            ),
            (0, 2, 2, 3)
        );
        assert!(!c.samples.contains(&1));
        // A long episode keeps what a clip can hold, not everything said.
        for _ in 0..100 {
            r.utterance(ep, vec![4; 8000]);
        }
        let kept: usize = r.episodes.lock().unwrap()[&ep].utterances.len();
        assert_eq!(kept, UTTERANCES_MAX_S);
        r.forget(ep);
        assert!(r.clip(ep, 10.0).is_none());
    }

    #[test]
    fn the_wav_holds_the_same_samples() {
        let s: Vec<i16> = (0..800).map(|i| (i * 37 % 2000 - 1000) as i16).collect();
        let bytes = wav(&s, 8000);
        let mut r = hound::WavReader::new(std::io::Cursor::new(bytes)).unwrap();
        assert_eq!(r.spec().sample_rate, 8000);
        let back: Vec<i16> = r.samples::<i16>().map(Result::unwrap).collect();
        assert_eq!(back, s);
    }

    #[test]
    fn upsampling_keeps_a_tone_and_its_level() {
        let tone: Vec<i16> = (0..800)
            .map(|i| {
                (10000.0 * (2.0 * std::f64::consts::PI * 500.0 * i as f64 / 8000.0).sin()) as i16
            })
            .collect();
        let up = upsample2(&tone);
        assert_eq!(up.len(), 1600);
        // The even samples are the originals (to within the filter's ripple).
        let err = (100..700)
            .map(|i| (i32::from(up[2 * i]) - i32::from(tone[i])).abs())
            .max()
            .unwrap();
        assert!(err < 400, "{err}");
        let peak = up[200..1400].iter().map(|s| s.abs()).max().unwrap();
        assert!((9000..=10800).contains(&peak), "{peak}");
    }
}
