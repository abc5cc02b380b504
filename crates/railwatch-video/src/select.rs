//! Which decoded frames become keyframes: the paper's "every 100th frame, without the
//! first and last 20 seconds" rule, or one frame every N seconds.
//!
//! Pure bookkeeping on (frame number, time) pairs; no decoding happens here.

use serde::{Deserialize, Serialize};

/// Slack for comparing frame times with the wanted times, in seconds (well below any
/// frame interval, above the rounding of rational time stamps).
const TIME_EPS: f64 = 1e-6;

/// Which frames of a flight to keep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct KeyframeConfig {
    /// Keep frames whose number (from 0, in presentation order) is a multiple of this.
    /// Ignored when `every_seconds` is set.
    pub every: u64,
    /// Keep one frame every this many seconds instead: the first frame at or after
    /// `skip_start_s`, `skip_start_s + every_seconds`, ...
    pub every_seconds: Option<f64>,
    /// Seconds skipped at the start (take-off).
    pub skip_start_s: f64,
    /// Seconds skipped at the end (landing). Needs the video's duration; when the
    /// container does not give one, nothing is skipped at the end and a warning says so.
    pub skip_end_s: f64,
}

impl Default for KeyframeConfig {
    fn default() -> Self {
        Self {
            every: 100,
            every_seconds: None,
            skip_start_s: 20.0,
            skip_end_s: 20.0,
        }
    }
}

impl KeyframeConfig {
    /// Checks the numbers make sense; returns what is wrong.
    pub fn validate(&self) -> Result<(), String> {
        if self.every == 0 {
            return Err("keyframe `every` must be at least 1".into());
        }
        if let Some(s) = self.every_seconds {
            if !(s.is_finite() && s > 0.0) {
                return Err(format!("keyframe `every_seconds` = {s} must be positive"));
            }
        }
        for (name, v) in [
            ("skip_start_s", self.skip_start_s),
            ("skip_end_s", self.skip_end_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("keyframe `{name}` = {v} must be zero or positive"));
            }
        }
        Ok(())
    }
}

/// What to do with one decoded frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Decision {
    Skip,
    Keep,
    /// Past the end of the wanted range: no later frame will be kept either.
    Done,
}

/// Applies a [`KeyframeConfig`] to frames in presentation order.
#[derive(Debug, Clone)]
pub(crate) struct Selector {
    every: u64,
    every_seconds: Option<f64>,
    start: f64,
    end: Option<f64>,
    next_time: f64,
}

impl Selector {
    /// `duration_s`: the video's length, when known (the end skip needs it).
    pub(crate) fn new(cfg: &KeyframeConfig, duration_s: Option<f64>) -> Self {
        Self {
            every: cfg.every.max(1),
            every_seconds: cfg.every_seconds,
            start: cfg.skip_start_s,
            end: duration_s.map(|d| d - cfg.skip_end_s),
            next_time: cfg.skip_start_s,
        }
    }

    pub(crate) fn decide(&mut self, index: u64, time_s: f64) -> Decision {
        if let Some(end) = self.end {
            if time_s > end + TIME_EPS {
                return Decision::Done;
            }
        }
        if time_s + TIME_EPS < self.start {
            return Decision::Skip;
        }
        match self.every_seconds {
            Some(step) => {
                if time_s + TIME_EPS < self.next_time {
                    return Decision::Skip;
                }
                // The next wanted time strictly after this frame (a gap in the video
                // must not produce a burst of frames).
                let k = ((time_s + TIME_EPS - self.start) / step).floor() + 1.0;
                self.next_time = self.start + k * step;
                Decision::Keep
            }
            None if index % self.every == 0 => Decision::Keep,
            None => Decision::Skip,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(cfg: &KeyframeConfig, n: u64, fps: f64, duration: Option<f64>) -> Vec<u64> {
        let mut s = Selector::new(cfg, duration);
        let mut kept = vec![];
        for i in 0..n {
            match s.decide(i, i as f64 / fps) {
                Decision::Keep => kept.push(i),
                Decision::Skip => {}
                Decision::Done => break,
            }
        }
        kept
    }

    #[test]
    fn paper_rule_every_100th_without_first_and_last_20_s() {
        // 2 minutes at 30 fps: frames 600..=3000 are inside [20 s, 100 s].
        let kept = run(&KeyframeConfig::default(), 3600, 30.0, Some(120.0));
        let want: Vec<u64> = (600..=3000).filter(|i| i % 100 == 0).collect();
        assert_eq!(kept, want);
    }

    #[test]
    fn unknown_duration_keeps_the_end() {
        let cfg = KeyframeConfig {
            every: 10,
            skip_start_s: 1.0,
            skip_end_s: 1.0,
            every_seconds: None,
        };
        assert_eq!(run(&cfg, 50, 10.0, None), vec![10, 20, 30, 40]);
        assert_eq!(run(&cfg, 50, 10.0, Some(5.0)), vec![10, 20, 30, 40]);
        assert_eq!(run(&cfg, 50, 10.0, Some(4.9)), vec![10, 20, 30]);
    }

    #[test]
    fn every_seconds_takes_first_frame_at_or_after_each_step() {
        let cfg = KeyframeConfig {
            every: 1,
            every_seconds: Some(1.5),
            skip_start_s: 1.0,
            skip_end_s: 0.0,
        };
        // 7 fps: times k/7. Wanted 1.0, 2.5, 4.0, 5.5 -> frames 7, 18 (2.571), 28, 39 (5.571).
        assert_eq!(run(&cfg, 42, 7.0, Some(6.0)), vec![7, 18, 28, 39]);
    }

    #[test]
    fn video_shorter_than_both_skips_gives_nothing() {
        assert!(run(&KeyframeConfig::default(), 900, 30.0, Some(30.0)).is_empty());
    }

    #[test]
    fn validate_rejects_nonsense() {
        let ok = KeyframeConfig::default();
        assert!(ok.validate().is_ok());
        assert!(KeyframeConfig {
            every: 0,
            ..ok.clone()
        }
        .validate()
        .is_err());
        assert!(KeyframeConfig {
            every_seconds: Some(0.0),
            ..ok.clone()
        }
        .validate()
        .is_err());
        assert!(KeyframeConfig {
            skip_end_s: f64::NAN,
            ..ok
        }
        .validate()
        .is_err());
    }
}
