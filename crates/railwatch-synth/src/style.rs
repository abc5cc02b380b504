//! Difficulty presets: how much clutter, how many distractors, how harsh the
//! photometric degradations are. Only numbers live here.

use serde::{Deserialize, Serialize};

/// Difficulty of the generated scenes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Style {
    /// Few distractors, wide posts, mild camera angles, clean pictures.
    Easy,
    /// The full range the detectors must handle.
    #[default]
    Default,
    /// More clutter, harsher light and optics, steeper views.
    Hard,
    /// Each scene drawn as `Default` or `Hard`, half and half (see
    /// [`Style::for_scene`]): for training sets. On 30 + 30 unseen 1080p
    /// scenes, a cascade trained on 30 default and 30 hard-style scenes
    /// scored strict F1 0.664 / 0.532 (default / hard test style), one
    /// trained on 60 default-style scenes 0.674 / 0.517.
    Mixed,
}

impl std::fmt::Display for Style {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Style::Easy => "easy",
            Style::Default => "default",
            Style::Hard => "hard",
            Style::Mixed => "mixed",
        })
    }
}

/// An unknown style name.
#[derive(Debug, thiserror::Error)]
#[error("unknown style {0:?}: expected easy, default, hard or mixed")]
pub struct ParseStyleError(pub String);

impl std::str::FromStr for Style {
    type Err = ParseStyleError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "easy" => Ok(Style::Easy),
            "default" | "normal" => Ok(Style::Default),
            "hard" => Ok(Style::Hard),
            "mixed" | "mix" => Ok(Style::Mixed),
            _ => Err(ParseStyleError(s.to_string())),
        }
    }
}

/// The numbers a style sets.
#[derive(Debug, Clone, Copy)]
pub struct Knobs {
    /// Multiplier on interior clutter counts.
    pub clutter: f32,
    /// Multiplier on distractor probabilities.
    pub distract: f32,
    /// Multiplier on photometric degradations.
    pub photo: f32,
    /// Post width range, metres.
    pub post_w: (f32, f32),
    /// Floors in view.
    pub floors: (f32, f32),
    /// Largest yaw against the facade, degrees.
    pub yaw_max: f32,
    pub pitch_max: f32,
    pub roll_max: f32,
}

impl Style {
    /// The style of a scene whose draw (a well-mixed hash of its seed, split
    /// and index) is `draw`: `Mixed` gives `Default` for an even draw and
    /// `Hard` for an odd one; every other style is itself.
    pub fn for_scene(self, draw: u64) -> Style {
        match self {
            Style::Mixed if draw & 1 == 0 => Style::Default,
            Style::Mixed => Style::Hard,
            s => s,
        }
    }

    /// The numbers of this style (`Mixed`: those of `Default`; a scene of a
    /// mixed set gets its own style from [`Style::for_scene`] first).
    pub fn knobs(self) -> Knobs {
        match self {
            Style::Easy => Knobs {
                clutter: 0.4,
                distract: 0.35,
                photo: 0.35,
                post_w: (0.07, 0.10),
                floors: (3.0, 5.0),
                yaw_max: 25.0,
                pitch_max: 8.0,
                roll_max: 1.5,
            },
            Style::Default | Style::Mixed => Knobs {
                clutter: 1.0,
                distract: 1.0,
                photo: 1.0,
                post_w: (0.05, 0.10),
                floors: (3.0, 8.0),
                yaw_max: 50.0,
                pitch_max: 15.0,
                roll_max: 4.0,
            },
            Style::Hard => Knobs {
                clutter: 1.5,
                distract: 1.6,
                photo: 1.5,
                post_w: (0.045, 0.09),
                floors: (3.5, 9.0),
                yaw_max: 55.0,
                pitch_max: 15.0,
                roll_max: 4.0,
            },
        }
    }
}
