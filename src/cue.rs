//! The cue vocabulary (SPEC §2), shared by perception, the controller and
//! the records. Names serialise exactly as the spec writes them, because
//! they appear in JSONL files, webhook payloads and the API.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Everything a perception path can confirm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Cue {
    ClutchingChest,
    Headache,
    PossibleCollapse,
    Staggering,
    Waving,
    Palm,
    Normal,
}

/// The four cues that may mean distress and so open an episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistressCue {
    ClutchingChest,
    Headache,
    PossibleCollapse,
    Staggering,
}

impl DistressCue {
    pub const ALL: [DistressCue; 4] = [
        DistressCue::ClutchingChest,
        DistressCue::Headache,
        DistressCue::PossibleCollapse,
        DistressCue::Staggering,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            DistressCue::ClutchingChest => "clutching_chest",
            DistressCue::Headache => "headache",
            DistressCue::PossibleCollapse => "possible_collapse",
            DistressCue::Staggering => "staggering",
        }
    }
}

impl From<DistressCue> for Cue {
    fn from(c: DistressCue) -> Cue {
        match c {
            DistressCue::ClutchingChest => Cue::ClutchingChest,
            DistressCue::Headache => Cue::Headache,
            DistressCue::PossibleCollapse => Cue::PossibleCollapse,
            DistressCue::Staggering => Cue::Staggering,
        }
    }
}

impl Cue {
    pub const ALL: [Cue; 7] = [
        Cue::ClutchingChest,
        Cue::Headache,
        Cue::PossibleCollapse,
        Cue::Staggering,
        Cue::Waving,
        Cue::Palm,
        Cue::Normal,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Cue::ClutchingChest => "clutching_chest",
            Cue::Headache => "headache",
            Cue::PossibleCollapse => "possible_collapse",
            Cue::Staggering => "staggering",
            Cue::Waving => "waving",
            Cue::Palm => "palm",
            Cue::Normal => "normal",
        }
    }

    /// The distress cue this is, if it is one.
    pub fn distress(self) -> Option<DistressCue> {
        match self {
            Cue::ClutchingChest => Some(DistressCue::ClutchingChest),
            Cue::Headache => Some(DistressCue::Headache),
            Cue::PossibleCollapse => Some(DistressCue::PossibleCollapse),
            Cue::Staggering => Some(DistressCue::Staggering),
            Cue::Waving | Cue::Palm | Cue::Normal => None,
        }
    }
}

impl fmt::Display for Cue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl fmt::Display for DistressCue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown cue `{0}` (expected one of clutching_chest, headache, possible_collapse, staggering, waving, palm, normal)"
)]
pub struct UnknownCue(pub String);

impl FromStr for Cue {
    type Err = UnknownCue;
    fn from_str(s: &str) -> Result<Cue, UnknownCue> {
        Cue::ALL
            .into_iter()
            .find(|c| c.as_str() == s)
            .ok_or_else(|| UnknownCue(s.to_owned()))
    }
}

/// Which perception path confirmed a cue. The two are never fused (SPEC §4),
/// so every cue keeps its origin all the way into the alert and the records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CuePath {
    Pose,
    Rgb,
    /// Injected through the API or a script (trials, Wizard-of-Oz).
    Injected,
}

impl fmt::Display for CuePath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            CuePath::Pose => "pose",
            CuePath::Rgb => "rgb",
            CuePath::Injected => "injected",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_through_str_and_json() {
        for c in Cue::ALL {
            assert_eq!(c.as_str().parse::<Cue>().unwrap(), c);
            let json = serde_json::to_string(&c).unwrap();
            assert_eq!(json, format!("\"{}\"", c.as_str()));
        }
        for d in DistressCue::ALL {
            assert_eq!(Cue::from(d).distress(), Some(d));
            assert_eq!(Cue::from(d).as_str(), d.as_str());
        }
        assert_eq!(Cue::Waving.distress(), None);
        let err = "falling".parse::<Cue>().unwrap_err();
        assert!(err.to_string().contains("`falling`"), "{err}");
    }
}
