//! A recogniser for the person's own voice: a few recordings of each
//! answer, made at installation ("help me", "I'm okay", in their words
//! and accent), compared with each utterance by dynamic time warping over
//! mel-cepstral features. Speaker-dependent isolated-word recognition, the
//! classic kind: no model to download, and it hears the one voice it was
//! given far better than a general recogniser hears telephone-band audio.
//! Anything not close enough to a recording is no answer.

use super::Phrases;
use super::recogniser::{Recognise, RecogniseError};
use std::path::Path;

const FRAME: usize = 200; // 25 ms at 8 kHz
const HOP: usize = 80; // 10 ms
const NFFT: usize = 256;
const MELS: usize = 20;
const CEPS: usize = 12;
/// Frames this far (dB, power) under the loudest are the room, not the
/// words, at either end.
const TRIM_DB: f64 = 10.0;

/// An utterance's mel band powers, and its room's level per band.
#[derive(Debug, Clone)]
pub struct Mel {
    pub frames: Vec<[f64; MELS]>,
    pub floor: [f64; MELS],
}

/// Mel-cepstral features of 8 kHz audio: a feature vector per 10 ms, the
/// quiet frames at either end trimmed, the mean removed (cepstral mean
/// normalisation: the microphone's and the room's colour go).
#[derive(Debug)]
pub struct Features {
    window: Vec<f64>,
    filters: Vec<Vec<(usize, f64)>>,
    cos: Vec<Vec<f64>>,
    sin: Vec<Vec<f64>>,
    dct: Vec<Vec<f64>>,
}

impl Default for Features {
    fn default() -> Self {
        Features::new()
    }
}

impl Features {
    pub fn new() -> Features {
        use std::f64::consts::PI;
        let window = (0..FRAME)
            .map(|i| 0.54 - 0.46 * (2.0 * PI * i as f64 / (FRAME - 1) as f64).cos())
            .collect();
        let bins = NFFT / 2 + 1;
        let cos = (0..bins)
            .map(|k| {
                (0..NFFT)
                    .map(|n| (2.0 * PI * (k * n) as f64 / NFFT as f64).cos())
                    .collect()
            })
            .collect();
        let sin = (0..bins)
            .map(|k| {
                (0..NFFT)
                    .map(|n| (2.0 * PI * (k * n) as f64 / NFFT as f64).sin())
                    .collect()
            })
            .collect();
        let mel = |f: f64| 2595.0 * (1.0 + f / 700.0).log10();
        let hz = |m: f64| 700.0 * (10f64.powf(m / 2595.0) - 1.0);
        let (lo, hi) = (mel(100.0), mel(3800.0));
        let edges: Vec<f64> = (0..MELS + 2)
            .map(|i| hz(lo + (hi - lo) * i as f64 / (MELS + 1) as f64) * NFFT as f64 / 8000.0)
            .collect();
        let filters = (0..MELS)
            .map(|m| {
                let (a, b, c) = (edges[m], edges[m + 1], edges[m + 2]);
                (0..bins)
                    .filter_map(|k| {
                        let k_f = k as f64;
                        let w = if k_f > a && k_f <= b {
                            (k_f - a) / (b - a)
                        } else if k_f > b && k_f < c {
                            (c - k_f) / (c - b)
                        } else {
                            0.0
                        };
                        (w > 0.0).then_some((k, w))
                    })
                    .collect()
            })
            .collect();
        let dct = (1..=CEPS)
            .map(|c| {
                (0..MELS)
                    .map(|m| (PI * c as f64 * (m as f64 + 0.5) / MELS as f64).cos())
                    .collect()
            })
            .collect();
        Features {
            window,
            filters,
            cos,
            sin,
            dct,
        }
    }

    /// Mel-cepstra with no noise floor (a quiet recording).
    #[cfg(test)]
    pub fn of(&self, samples: &[i16]) -> Vec<[f64; CEPS]> {
        let mel = self.mel(samples);
        self.cepstra(&mel.frames, &[0.0; MELS])
    }

    /// Mel band powers per frame, the quiet ends trimmed, and the room's
    /// own level in each band (from all frames, the trimmed ones too).
    pub fn mel(&self, samples: &[i16]) -> Mel {
        let mut frames = Vec::new();
        let mut energies = Vec::new();
        let mut start = 0;
        let mut buf = vec![0.0; NFFT];
        while start + FRAME <= samples.len() {
            let s = &samples[start..start + FRAME];
            buf.fill(0.0);
            let mut prev = if start > 0 {
                f64::from(samples[start - 1])
            } else {
                0.0
            };
            let mut energy = 0.0;
            for (i, x) in s.iter().enumerate() {
                let x = f64::from(*x);
                let y = x - 0.97 * prev;
                prev = x;
                buf[i] = y * self.window[i];
                energy += x * x;
            }
            let power: Vec<f64> = self
                .cos
                .iter()
                .zip(&self.sin)
                .map(|(c, sn)| {
                    let (mut re, mut im) = (0.0, 0.0);
                    for n in 0..FRAME {
                        re += buf[n] * c[n];
                        im -= buf[n] * sn[n];
                    }
                    re * re + im * im
                })
                .collect();
            let mut mel = [0.0; MELS];
            for (m, f) in mel.iter_mut().zip(&self.filters) {
                *m = f.iter().map(|(k, w)| power[*k] * w).sum::<f64>();
            }
            frames.push(mel);
            energies.push((energy / FRAME as f64 + 1.0).ln());
            start += HOP;
        }
        // Trim the ends that are more than TRIM_DB (in power) under the
        // loudest frame: the room before and after the words.
        let peak = energies.iter().copied().fold(f64::MIN, f64::max);
        let loud = |e: &f64| *e > peak - TRIM_DB / 10.0 * std::f64::consts::LN_10;
        let first = energies.iter().position(loud).unwrap_or(0);
        let last = energies.iter().rposition(loud).map_or(0, |i| i + 1);
        let mut floor = [0.0; MELS];
        for (m, f) in floor.iter_mut().enumerate() {
            let mut band: Vec<f64> = frames.iter().map(|x| x[m]).collect();
            band.sort_by(f64::total_cmp);
            *f = band.get(band.len() / 5).copied().unwrap_or(0.0);
        }
        Mel {
            frames: frames
                .get(first..last)
                .map(<[_]>::to_vec)
                .unwrap_or_default(),
            floor,
        }
    }

    /// Cepstra of mel frames seen through `floor` (every band raised to at
    /// least the room's level: a quiet recording and a noisy utterance are
    /// compared as if both were in the same room), mean removed.
    pub fn cepstra(&self, mel: &[[f64; MELS]], floor: &[f64; MELS]) -> Vec<[f64; CEPS]> {
        let mut frames: Vec<[f64; CEPS]> = mel
            .iter()
            .map(|m| {
                let logmel: Vec<f64> = m
                    .iter()
                    .zip(floor)
                    .map(|(x, f)| (x.max(*f) + 1.0).ln())
                    .collect();
                let mut v = [0.0; CEPS];
                for (c, row) in self.dct.iter().enumerate() {
                    v[c] = row.iter().zip(&logmel).map(|(a, b)| a * b).sum();
                }
                v
            })
            .collect();
        if !frames.is_empty() {
            let n = frames.len() as f64;
            let mut mean = [0.0; CEPS];
            for f in &frames {
                for (m, x) in mean.iter_mut().zip(f) {
                    *m += x / n;
                }
            }
            for f in &mut frames {
                for (x, m) in f.iter_mut().zip(&mean) {
                    *x -= m;
                }
            }
        }
        frames
    }
}

/// The warped distance between two feature runs, per step of the path;
/// `None` when their lengths are too far apart (more than twice) to be the
/// same words.
pub fn dtw(a: &[[f64; CEPS]], b: &[[f64; CEPS]]) -> Option<f64> {
    let (n, m) = (a.len(), b.len());
    if n == 0 || m == 0 || n > 2 * m || m > 2 * n {
        return None;
    }
    let d = |i: usize, j: usize| {
        a[i].iter()
            .zip(&b[j])
            .map(|(x, y)| (x - y) * (x - y))
            .sum::<f64>()
            .sqrt()
    };
    let mut prev = vec![(f64::INFINITY, 0usize); m + 1];
    prev[0] = (0.0, 0);
    for i in 1..=n {
        let mut cur = vec![(f64::INFINITY, 0usize); m + 1];
        for j in 1..=m {
            let cost = d(i - 1, j - 1);
            let best = [prev[j - 1], prev[j], cur[j - 1]]
                .into_iter()
                .min_by(|x, y| x.0.total_cmp(&y.0))
                .unwrap_or((f64::INFINITY, 0));
            cur[j] = (best.0 + cost, best.1 + 1);
        }
        prev = cur;
    }
    let (total, steps) = prev[m];
    (total.is_finite() && steps > 0).then(|| total / steps as f64)
}

#[derive(Debug)]
pub struct Templates {
    features: Features,
    /// (phrase, its recordings' mel frames)
    recordings: Vec<(String, Mel)>,
    threshold: f64,
}

impl Templates {
    /// `dir/<phrase>/*.wav`: every phrase folder must be one of the
    /// configured answers, and at least one must hold a recording.
    pub fn load(
        dir: &Path,
        phrases: &Phrases,
        threshold: f64,
    ) -> Result<Templates, RecogniseError> {
        let setup = |m: String| {
            RecogniseError::Setup(format!("voice.templates_dir {}: {m}", dir.display()))
        };
        let known: Vec<String> = phrases.vocabulary().iter().map(|p| p.join(" ")).collect();
        let features = Features::new();
        let mut recordings = Vec::new();
        let entries = std::fs::read_dir(dir).map_err(|e| setup(e.to_string()))?;
        for e in entries.filter_map(Result::ok) {
            let name = e.file_name().to_string_lossy().into_owned();
            let phrase = super::words(&name).join(" ");
            if !e.path().is_dir() {
                continue;
            }
            if !known.contains(&phrase) {
                return Err(setup(format!(
                    "{name:?} is none of voice.help or voice.okay"
                )));
            }
            for w in std::fs::read_dir(e.path())
                .map_err(|e| setup(e.to_string()))?
                .filter_map(Result::ok)
            {
                let p = w.path();
                if p.extension().is_none_or(|x| x != "wav") {
                    continue;
                }
                let samples = read_8k(&p).map_err(|m| setup(format!("{}: {m}", p.display())))?;
                recordings.push((phrase.clone(), features.mel(&samples)));
            }
        }
        if recordings.is_empty() {
            return Err(setup(
                "no recordings (<phrase>/*.wav, 8 or 16 kHz mono)".into(),
            ));
        }
        recordings.sort_by(|a, b| a.0.cmp(&b.0));
        Ok(Templates {
            features,
            recordings,
            threshold,
        })
    }

    /// The closest phrase and its distance.
    pub fn closest(&self, samples: &[i16]) -> Option<(&str, f64)> {
        let heard = self.features.mel(samples);
        self.recordings
            .iter()
            .filter_map(|(p, r)| {
                // Both through the louder of the two rooms.
                let mut floor = heard.floor;
                for (f, g) in floor.iter_mut().zip(&r.floor) {
                    *f = f.max(*g);
                }
                let a = self.features.cepstra(&heard.frames, &floor);
                let b = self.features.cepstra(&r.frames, &floor);
                dtw(&a, &b).map(|d| (p.as_str(), d))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }
}

impl Recognise for Templates {
    fn name(&self) -> &str {
        "templates"
    }

    fn recognise(&mut self, samples: &[i16]) -> Result<String, RecogniseError> {
        Ok(match self.closest(samples) {
            Some((phrase, d)) if d <= self.threshold => phrase.to_owned(),
            _ => String::new(),
        })
    }
}

/// A 16-bit mono WAV at 8 kHz (16 kHz is halved).
pub fn read_8k(path: &Path) -> Result<Vec<i16>, String> {
    let mut r = hound::WavReader::open(path).map_err(|e| e.to_string())?;
    let spec = r.spec();
    if spec.channels != 1
        || spec.bits_per_sample != 16
        || spec.sample_format != hound::SampleFormat::Int
    {
        return Err("must be 16-bit mono PCM".into());
    }
    let s: Vec<i16> = r
        .samples::<i16>()
        .collect::<Result<_, _>>()
        .map_err(|e| e.to_string())?;
    match spec.sample_rate {
        8000 => Ok(s),
        // Pairs averaged: the recordings are only a reference.
        16000 => Ok(s
            .chunks(2)
            .map(|c| ((i32::from(c[0]) + i32::from(*c.get(1).unwrap_or(&c[0]))) / 2) as i16)
            .collect()),
        r => Err(format!("{r} Hz: must be 8000 or 16000")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tone(hz: &[f64], secs: f64) -> Vec<i16> {
        let n = (secs * 8000.0) as usize;
        (0..n)
            .map(|i| {
                let t = i as f64 / 8000.0;
                // Each part of the "word" in its own pitch.
                let part = hz[(i * hz.len() / n).min(hz.len() - 1)];
                (6000.0 * (2.0 * std::f64::consts::PI * part * t).sin()) as i16
            })
            .collect()
    }

    #[test]
    fn the_same_word_said_slower_is_near_and_another_is_far() {
        let f = Features::new();
        let word = f.of(&tone(&[300.0, 900.0, 2000.0], 0.6));
        let slower = f.of(&tone(&[300.0, 900.0, 2000.0], 0.8));
        let other = f.of(&tone(&[2500.0, 400.0, 1200.0], 0.6));
        let near = dtw(&word, &slower).unwrap();
        let far = dtw(&word, &other).unwrap();
        assert!(near * 3.0 < far, "{near} vs {far}");
        assert!(
            dtw(&word, &f.of(&tone(&[300.0], 0.1))).is_none(),
            "lengths too far apart"
        );
    }
}
