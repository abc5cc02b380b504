//! Colours and words shared by the annotated images and the HTML legend, so that the
//! report's legend describes exactly what the pictures show.

use image::Rgb;
use railwatch_core::Stage;

/// What a mark on an annotated picture means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mark {
    /// A guardrail post that was found and kept.
    Post,
    /// A post the detector scored below its threshold, kept because it stands
    /// where the regular spacing expects one.
    RecoveredPost,
    /// A candidate dropped because its foot is not on a floor edge.
    DroppedByFloors,
    /// A candidate dropped because it breaks the regular post spacing.
    DroppedBySpacing,
    /// A candidate dropped by the detector's own clean-up.
    DroppedByDetector,
    /// A detected floor edge (slab line).
    FloorLine,
    /// Where a post should stand but none was found.
    MissingPost,
    /// Open slab edge without guardrail.
    UnprotectedEdge,
    /// A post in the hand-made ground truth.
    GroundTruth,
}

impl Mark {
    /// All marks, in legend order (hazards first).
    pub const ALL: [Mark; 9] = [
        Mark::MissingPost,
        Mark::UnprotectedEdge,
        Mark::Post,
        Mark::RecoveredPost,
        Mark::FloorLine,
        Mark::DroppedByFloors,
        Mark::DroppedBySpacing,
        Mark::DroppedByDetector,
        Mark::GroundTruth,
    ];

    /// The mark for a detection removed by `stage`.
    pub fn dropped_by(stage: Stage) -> Mark {
        match stage {
            Stage::Floors => Mark::DroppedByFloors,
            Stage::Spacing => Mark::DroppedBySpacing,
            Stage::Detector => Mark::DroppedByDetector,
        }
    }

    pub fn color(self) -> Rgb<u8> {
        Rgb(match self {
            Mark::Post => [40, 200, 60],
            Mark::RecoveredPost => [0, 230, 230],
            Mark::DroppedByFloors => [60, 150, 255],
            Mark::DroppedBySpacing => [200, 80, 230],
            Mark::DroppedByDetector => [150, 150, 150],
            Mark::FloorLine => [255, 215, 0],
            Mark::MissingPost => [255, 30, 30],
            Mark::UnprotectedEdge => [255, 110, 0],
            Mark::GroundTruth => [255, 255, 255],
        })
    }

    /// `#rrggbb` for CSS.
    pub fn css(self) -> String {
        let Rgb([r, g, b]) = self.color();
        format!("#{r:02x}{g:02x}{b:02x}")
    }

    /// Short legend text on the pictures.
    pub fn short(self) -> &'static str {
        match self {
            Mark::Post => "Post found",
            Mark::RecoveredPost => "Post found by its spacing",
            Mark::DroppedByFloors => "Ignored: not on a floor edge",
            Mark::DroppedBySpacing => "Ignored: breaks post spacing",
            Mark::DroppedByDetector => "Ignored by detector",
            Mark::FloorLine => "Floor edge",
            Mark::MissingPost => "MISSING POST",
            Mark::UnprotectedEdge => "UNPROTECTED EDGE",
            Mark::GroundTruth => "Ground truth post",
        }
    }

    /// Plain-language explanation for the report's legend.
    pub fn explain(self) -> &'static str {
        match self {
            Mark::Post => "a guardrail post that was found (thin green box).",
            Mark::RecoveredPost => {
                "a faint guardrail post, counted because it stands exactly where the spacing of \
                 its neighbours puts one (thin cyan box)."
            }
            Mark::DroppedByFloors => {
                "something that looked like a post but does not stand on a floor edge, so it was \
                 not counted (thin blue box)."
            }
            Mark::DroppedBySpacing => {
                "something that looked like a post but does not fit the regular spacing of the \
                 posts around it, so it was not counted (thin purple box)."
            }
            Mark::DroppedByDetector => "a weaker duplicate of another detection (thin grey box).",
            Mark::FloorLine => "the edge of a concrete floor slab, where guardrails must stand.",
            Mark::MissingPost => {
                "HAZARD: a post should stand here, going by the spacing of its neighbours, but \
                 none was seen (dashed red box). Check the guardrail at this spot."
            }
            Mark::UnprotectedEdge => {
                "HAZARD: a stretch of floor edge with no guardrail at all (thick orange line). \
                 People can fall here."
            }
            Mark::GroundTruth => "a post marked by hand, shown to judge the result (white box).",
        }
    }
}
