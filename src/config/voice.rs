//! `[voice]`: hearing the answer (docs/voice.md, "Hearing the answer"). Off by
//! default: it needs the voice-activity model (`scripts/prepare-models
//! --vad`) and a camera or microphone with audio.

use super::validate::Rule::{Between, Seconds};
use super::validate::Validator;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct Voice {
    pub enabled: bool,
    /// `stream`: the camera stream's own audio track, decoded in the same
    /// FFmpeg session as the video; `alsa:DEVICE`: a microphone on the
    /// Jetson (recorded with `arecord -D DEVICE`).
    pub input: String,
    /// Silero VAD (`silero_vad.onnx`, 8 kHz).
    pub model: String,
    /// Speech starts when the model's probability reaches this, and ends
    /// after `end_silence_s` below `threshold - 0.15`.
    pub threshold: f64,
    pub end_silence_s: f64,
    /// Shorter bursts are not speech (a click, a door).
    pub min_speech_s: f64,
    /// A longer run is cut and heard in pieces (a television).
    pub max_utterance_s: f64,
    /// The camera stream's audio held (compressed, in memory only) before a
    /// window opens, so an answer that starts as the question ends is heard
    /// whole. A microphone (`alsa:`) is opened with the window and has none.
    pub preroll_s: f64,
    /// Audio from the loudspeaker's own question that reaches the
    /// microphone: nothing heard until this long after the question was
    /// said is an answer (the stream's audio is dated back by
    /// `camera.stream_delay_s` first).
    pub echo_s: f64,
    /// `whisper` (built in: Whisper tiny.en, any voice), `pocketsphinx`
    /// (built in, weak on real voices), `templates` (the person's own
    /// recordings), `command` (a program the installer provides: `command`
    /// below), or `none` (voice activity only: every answer is
    /// unrecognised speech, which never stands down).
    pub recogniser: Recogniser,
    /// `recogniser = "whisper"`: the folder `scripts/prepare-models
    /// --whisper` fills (the encoder, the decoder and `whisper.json`).
    pub whisper_model: String,
    /// `recogniser = "whisper"`: how much less likely (natural log) than
    /// the model's own transcription an answer may be and still be heard.
    pub answer_margin: f64,
    /// `recogniser = "whisper"`: how much less likely than the model's own
    /// transcription every call for help must be for an "I'm okay" to
    /// count.
    pub okay_margin: f64,
    /// `recogniser = "whisper"`: how many other words an utterance may
    /// hold besides the answer ("yes, I'm fine, thanks"); more is a
    /// sentence that happens to contain one (a television's "press 0 for
    /// help").
    pub answer_extra_words: u32,
    /// `recogniser = "command"`: the program and its arguments; the
    /// utterance's WAV file (16-bit mono, `rate` Hz) is appended, and the
    /// words heard are read from its standard output.
    pub command: Vec<String>,
    /// Sample rate of the WAV handed to the recogniser.
    pub rate: u32,
    /// PocketSphinx's acoustic model and pronunciation dictionary.
    pub pocketsphinx_hmm: String,
    pub pocketsphinx_dict: String,
    /// `recogniser = "templates"`: one folder per phrase (named as in
    /// `help` / `okay`), each holding WAV recordings of it.
    pub templates_dir: String,
    /// The largest distance (mean per frame of the warped path, in
    /// cepstral units) at which an utterance is taken for a template's
    /// phrase.
    pub template_threshold: f64,
    /// The recogniser's longest run per utterance.
    pub recognise_timeout_s: f64,
    /// Phrases that escalate at once.
    pub help: Vec<String>,
    /// Phrases that stand down only once confirmed.
    pub okay: Vec<String>,
    /// Whether a second "I'm okay" / "yes", after the confirmation
    /// question, confirms (else only the button, a wave or the API does:
    /// for a room whose television talks back).
    pub confirm_by_voice: bool,
    /// The longest recording an alert carries.
    pub clip_max_s: f64,
    /// Days a voice answer is kept with its episode; 0: deleted when the
    /// episode ends.
    pub keep_days: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Recogniser {
    #[default]
    Whisper,
    Pocketsphinx,
    /// The person's own voice: recordings of each answer, enrolled at
    /// installation (`templates_dir`), matched by dynamic time warping.
    Templates,
    Command,
    None,
}

impl Default for Voice {
    fn default() -> Self {
        let s = |v: &[&str]| v.iter().map(|p| (*p).to_owned()).collect();
        Voice {
            enabled: false,
            input: "stream".into(),
            model: "models/silero_vad.onnx".into(),
            threshold: 0.5,
            end_silence_s: 0.3,
            min_speech_s: 0.15,
            max_utterance_s: 6.0,
            preroll_s: 2.0,
            echo_s: 0.8,
            recogniser: Recogniser::Whisper,
            whisper_model: "models/whisper-tiny.en".into(),
            answer_margin: 1.5,
            okay_margin: 3.0,
            answer_extra_words: 2,
            command: Vec::new(),
            rate: 16000,
            pocketsphinx_hmm: "/usr/share/pocketsphinx/model/en-us/en-us".into(),
            pocketsphinx_dict: "/usr/share/pocketsphinx/model/en-us/cmudict-en-us.dict".into(),
            templates_dir: "/var/lib/nuni/voice-templates".into(),
            template_threshold: 10.0,
            recognise_timeout_s: 3.0,
            help: s(&["help", "help me", "no", "call someone"]),
            okay: s(&["i'm okay", "i'm fine", "yes", "yeah"]),
            confirm_by_voice: true,
            clip_max_s: 10.0,
            keep_days: 30,
        }
    }
}

impl Voice {
    /// The ALSA device, for `input = "alsa:DEVICE"`.
    pub fn alsa_device(&self) -> Option<&str> {
        self.input.strip_prefix("alsa:")
    }

    pub(super) fn check(&self, v: &mut Validator<'_>) {
        if self.input != "stream" && self.alsa_device().is_none_or(str::is_empty) {
            v.problem(
                "voice.input",
                "must be \"stream\" (the camera's audio track) or \"alsa:DEVICE\" (e.g. \"alsa:plughw:1,0\")",
            );
        }
        if self.enabled && self.model.trim().is_empty() {
            v.problem(
                "voice.model",
                "must name the voice-activity model (scripts/prepare-models --vad)",
            );
        }
        v.rules(&[
            ("voice.threshold", self.threshold, Between(0.2, 0.95, "")),
            (
                "voice.end_silence_s",
                self.end_silence_s,
                Between(0.1, 2.0, "seconds"),
            ),
            (
                "voice.min_speech_s",
                self.min_speech_s,
                Between(0.03, 1.0, "seconds"),
            ),
            (
                "voice.max_utterance_s",
                self.max_utterance_s,
                Between(1.0, 15.0, "seconds"),
            ),
            (
                "voice.preroll_s",
                self.preroll_s,
                Between(0.0, 5.0, "seconds"),
            ),
            ("voice.echo_s", self.echo_s, Between(0.0, 3.0, "seconds")),
            (
                "voice.recognise_timeout_s",
                self.recognise_timeout_s,
                Seconds(10.0),
            ),
            (
                "voice.clip_max_s",
                self.clip_max_s,
                Between(1.0, 30.0, "seconds"),
            ),
        ]);
        if ![8000, 16000].contains(&self.rate) {
            v.problem("voice.rate", "must be 8000 or 16000");
        }
        if self.enabled
            && self.recogniser == Recogniser::Templates
            && self.templates_dir.trim().is_empty()
        {
            v.problem(
                "voice.templates_dir",
                "must name the folder of recordings when voice.recogniser = \"templates\"",
            );
        }
        if self.recogniser == Recogniser::Command && self.command.is_empty() {
            v.problem(
                "voice.command",
                "must name the recogniser's program when voice.recogniser = \"command\"",
            );
        }
        v.int_range("voice.keep_days", self.keep_days, 0, 3650);
        if self.recogniser == Recogniser::Whisper {
            if self.whisper_model.trim().is_empty() {
                v.problem(
                    "voice.whisper_model",
                    "must name the folder scripts/prepare-models --whisper fills when voice.recogniser = \"whisper\"",
                );
            }
            for (key, x) in [
                ("voice.answer_margin", self.answer_margin),
                ("voice.okay_margin", self.okay_margin),
            ] {
                v.range(
                    key,
                    x,
                    0.0,
                    50.0,
                    "must be between 0 and 50 (natural log of a likelihood ratio)",
                );
            }
            v.int_range("voice.answer_extra_words", self.answer_extra_words, 0, 20);
        }
        v.range(
            "voice.template_threshold",
            self.template_threshold,
            0.1,
            100.0,
            "must be between 0.1 and 100",
        );
        for (key, list) in [("voice.help", &self.help), ("voice.okay", &self.okay)] {
            if list.is_empty() {
                v.problem(key, "must hold at least one phrase");
            }
            for p in list {
                if crate::phrase::words(p).is_empty() {
                    v.problem(key, &format!("{p:?} holds no word"));
                } else if p.chars().count() > 40 {
                    v.problem(key, &format!("{p:?}: a phrase is at most 40 characters"));
                }
            }
        }
        let help: Vec<_> = self.help.iter().map(|p| crate::phrase::words(p)).collect();
        for p in &self.okay {
            if help.contains(&crate::phrase::words(p)) {
                v.problem("voice.okay", &format!("{p:?} is also in voice.help"));
            }
        }
    }

    /// While nuni listens, no prompt may hold an answer: the loudspeaker's
    /// echo, heard after `echo_s` (a speech command that returns before
    /// playback ends, a stream later than `camera.stream_delay_s`), would
    /// answer for the person: "Say yes again" would confirm its own "I'm
    /// okay", "say help" call for help nobody asked for.
    pub(super) fn check_prompts_hold_no_answer(
        &self,
        prompts: &super::controller::Prompts,
        v: &mut Validator<'_>,
    ) {
        if !self.enabled {
            return;
        }
        // Held whole, or (an answer of several words) its words in order
        // with others between: the listener drops what echoes a prompt, so
        // a prompt that holds an answer either way could cost the person
        // theirs. Refused here, no answer can ever be dropped as an echo.
        let holds = |said: &[String], answer: &[String]| {
            crate::phrase::contains(said, answer)
                || (answer.len() > 1 && crate::phrase::in_order(answer, said))
        };
        for (key, text) in prompts.keyed() {
            let said = crate::phrase::words(text);
            for (answers, list) in [("voice.help", &self.help), ("voice.okay", &self.okay)] {
                if let Some(a) = list.iter().find(|a| holds(&said, &crate::phrase::words(a))) {
                    v.problem(
                        key,
                        &format!("holds the answer {a:?} ({answers}): nuni would take the echo of its own prompt for the person's answer; word it without one"),
                    );
                }
            }
        }
    }
}
