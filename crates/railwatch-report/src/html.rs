//! `report.html`: one self-contained page (inline CSS, no scripts, no network) that a
//! safety manager can open offline. Hazards come first, with close-ups linking to the
//! full annotated frames; then a plain-language legend, the frame list, the spacing
//! chart, accuracy figures when there were labels, and the inputs and settings.
//!
//! Pictures are relative links (`annotated/...`, `thumbs/...`, `hazards/...`,
//! `plots/...`), so the folder can be zipped or copied as a whole.

use std::path::{Path, PathBuf};

use maud::{html, Markup, PreEscaped, DOCTYPE};
use railwatch_core::fsutil::write_atomic;

use crate::annotate::HazardKind;
use crate::data::{HazardEntry, ImageEntry, ReportData, Totals};
use crate::style::Mark;
use crate::ReportError;

/// File name of the report inside its folder.
pub const REPORT_FILE: &str = "report.html";

const CSS: &str = r#"
body{font-family:"DejaVu Sans",Verdana,Arial,sans-serif;margin:0;background:#f3f4f6;color:#1f2937;line-height:1.45}
main{max-width:1180px;margin:0 auto;padding:24px}
header{padding:28px 24px;color:#fff}
header.bad{background:#b91c1c}
header.good{background:#15803d}
header .inner{max-width:1180px;margin:0 auto}
header h1{margin:0 0 6px 0;font-size:30px}
header p{margin:2px 0;opacity:.95}
.cards{display:flex;flex-wrap:wrap;gap:14px;margin:18px 0}
.card{background:#fff;border-radius:10px;padding:14px 18px;min-width:150px;box-shadow:0 1px 3px rgba(0,0,0,.12)}
.card .n{font-size:32px;font-weight:bold;display:block}
.card.alert .n{color:#b91c1c}
section{background:#fff;border-radius:10px;padding:18px 22px;margin:18px 0;box-shadow:0 1px 3px rgba(0,0,0,.12)}
h2{margin-top:0}
.hazards{display:grid;grid-template-columns:repeat(auto-fill,minmax(260px,1fr));gap:14px}
.hazard{border:2px solid #e5e7eb;border-radius:8px;padding:10px;background:#fafafa}
.hazard.edge{border-color:#ff6e00}
.hazard.missing{border-color:#ff1e1e}
.hazard img{max-width:100%;display:block;margin:0 auto 8px auto;border-radius:4px}
.tag{display:inline-block;color:#fff;font-weight:bold;padding:1px 8px;border-radius:4px;margin-right:6px}
.tag.edge{background:#ff6e00}
.tag.missing{background:#ff1e1e}
.small{font-size:13px;color:#4b5563}
table{border-collapse:collapse;width:100%}
th,td{border-bottom:1px solid #e5e7eb;padding:6px 8px;text-align:left;vertical-align:top}
th{background:#f9fafb}
td.num,th.num{text-align:right}
tr.flag td{background:#fef2f2}
td img{max-width:220px;border-radius:4px}
.legend{list-style:none;padding:0}
.legend li{margin:8px 0;display:flex;align-items:flex-start;gap:10px}
.sw{flex:0 0 34px;height:18px;display:inline-block;box-sizing:border-box;margin-top:3px}
.plot{max-width:100%;border:1px solid #e5e7eb}
.notes li{color:#92400e}
footer{color:#6b7280;font-size:13px;text-align:center;padding:20px}
"#;

/// Writes `out_dir/report.html` from `data` atomically and returns its path.
///
/// # Errors
/// [`ReportError::Invalid`] when a picture path in `data` is absolute or leaves the
/// folder (the report must stay self-contained); [`ReportError::Write`] when writing fails.
pub fn write_report(out_dir: &Path, data: &ReportData) -> Result<PathBuf, ReportError> {
    let links = data
        .images
        .iter()
        .flat_map(|i| [&i.annotated, &i.thumbnail])
        .chain(data.hazards.iter().flat_map(|h| [&h.crop, &h.annotated]))
        .chain(data.spacing_plot.iter())
        .chain(data.pr_plot.iter());
    for l in links {
        check_relative(out_dir, l)?;
    }
    let page = render(data);
    let path = out_dir.join(REPORT_FILE);
    write_atomic(&path, page.into_string().as_bytes())?;
    Ok(path)
}

/// Rejects links that would not resolve inside the report folder.
fn check_relative(out_dir: &Path, link: &str) -> Result<(), ReportError> {
    let p = Path::new(link);
    let ok = !link.is_empty()
        && p.is_relative()
        && p.components()
            .all(|c| matches!(c, std::path::Component::Normal(_)));
    if ok {
        Ok(())
    } else {
        Err(ReportError::Invalid {
            path: out_dir.join(REPORT_FILE),
            message: format!(
                "picture link `{link}` must be a relative path inside the report folder"
            ),
        })
    }
}

/// Percent-encodes a relative path for an `href`/`src` attribute.
pub fn url(rel: &str) -> String {
    let mut s = String::with_capacity(rel.len());
    for b in rel.bytes() {
        match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'~' | b'/' => {
                s.push(b as char)
            }
            _ => s.push_str(&format!("%{b:02X}")),
        }
    }
    s
}

fn plural(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

/// "12 missing posts and 3 unprotected edges found in 34 frames".
pub fn headline(t: &Totals, frames_word: (&str, &str)) -> String {
    let what = plural(t.images, frames_word.0, frames_word.1);
    if t.missing_posts + t.unprotected_edges == 0 {
        format!("No missing posts or unprotected edges found in {what}")
    } else {
        format!(
            "{} and {} found in {what}",
            plural(t.missing_posts, "missing post", "missing posts"),
            plural(t.unprotected_edges, "unprotected edge", "unprotected edges")
        )
    }
}

fn where_text(file: &str, frame: Option<u64>, time_s: Option<f64>) -> String {
    // `video.mp4#frame=N` names the frame a second time: show the video's name only.
    let file = match frame {
        Some(_) => file.split("#frame=").next().unwrap_or(file),
        None => file,
    };
    match (frame, time_s) {
        (Some(f), Some(t)) => format!("{file} (frame {f}, {t:.1} s into the flight)"),
        (Some(f), None) => format!("{file} (frame {f})"),
        (None, Some(t)) => format!("{file} ({t:.1} s)"),
        (None, None) => file.to_string(),
    }
}

fn render(data: &ReportData) -> Markup {
    let t = data.totals();
    let video = data.images.iter().any(|i| i.frame.is_some());
    let words = if video {
        ("frame", "frames")
    } else {
        ("image", "images")
    };
    let bad = t.missing_posts + t.unprotected_edges > 0;
    let title = if data.title.is_empty() {
        "Guardrail inspection"
    } else {
        &data.title
    };
    html! {
        (DOCTYPE)
        html lang="en" {
            head {
                meta charset="utf-8";
                meta name="viewport" content="width=device-width, initial-scale=1";
                title { (title) }
                style { (PreEscaped(CSS)) }
            }
            body {
                header class=(if bad { "bad" } else { "good" }) {
                    div class="inner" {
                        h1 id="headline" { (headline(&t, words)) }
                        p { (title) " · " (data.created) }
                        @if bad {
                            p { (plural(t.images_with_hazards, words.0, words.1)) " of " (t.images)
                                " need attention. Each hazard is listed below with a close-up; click it to see the whole picture." }
                        } @else {
                            p { "No hazard was detected. This does not prove the guardrails are complete: check frames where few posts were found." }
                        }
                    }
                }
                main {
                    div class="cards" {
                        div class="card" { span class="n" id="total-images" { (t.images) } (words.1) " inspected" }
                        div class="card" { span class="n" id="total-posts" { (t.posts) } "guardrail posts found" }
                        div class=(if t.missing_posts > 0 { "card alert" } else { "card" }) {
                            span class="n" id="total-missing" { (t.missing_posts) } "missing posts" }
                        div class=(if t.unprotected_edges > 0 { "card alert" } else { "card" }) {
                            span class="n" id="total-edges" { (t.unprotected_edges) } "unprotected edges" }
                        div class="card" { span class="n" id="total-flagged" { (t.images_with_hazards) } (words.1) " with hazards" }
                    }
                    @if !data.notes.is_empty() {
                        section id="notes" {
                            h2 { "Please note" }
                            ul class="notes" { @for n in &data.notes { li { (n) } } }
                        }
                    }
                    section id="hazards" {
                        h2 { "Hazards (" (data.hazards.len()) ")" }
                        @if data.hazards.is_empty() {
                            p { "None found." }
                        } @else {
                            p class="small" { "Unprotected edges first, then missing posts. The tag (E1, M1, ...) is drawn next to the hazard on the full picture." }
                            div class="hazards" { @for h in &data.hazards { (hazard_card(h)) } }
                        }
                    }
                    section id="legend" {
                        h2 { "How to read the pictures" }
                        ul class="legend" {
                            @for m in Mark::ALL {
                                li { (swatch(m)) span { strong { (m.short()) } ": " (m.explain()) } }
                            }
                        }
                        p class="small" { "Floor lines are numbered 1, 2, ... from the top of each picture; they are not storey numbers." }
                    }
                    section id="frames" {
                        h2 { "All " (words.1) " (" (data.images.len()) ")" }
                        table {
                            thead { tr {
                                th { "Picture" } th { "File" } th class="num" { "Posts" }
                                th class="num" { "Missing posts" } th class="num" { "Unprotected edges" } th { "By floor line" }
                            } }
                            tbody { @for im in &data.images { (frame_row(im)) } }
                        }
                    }
                    @if let Some(p) = &data.spacing_plot {
                        section id="spacing" {
                            h2 { "Spacing of the posts" }
                            p { "Guardrail posts stand at a regular distance. The bars show the measured gaps between neighbouring posts (1 = the usual gap); the curves are the statistical model fitted to them. Gaps near 2 or 3 mean one or two posts are missing in between: that is how missing posts are found." }
                            img class="plot" src=(url(p)) alt="Histogram of gaps between neighbouring posts with the fitted model";
                        }
                    }
                    @if !data.evaluation.is_empty() || data.pr_plot.is_some() {
                        section id="accuracy" {
                            h2 { "Accuracy against hand-made labels" }
                            p class="small" { "Precision: share of reported posts that are real posts. Recall: share of real posts that were found. F1 combines both; AP summarises the precision-recall curve. Strict counts a detection only when its box overlaps a labelled post by at least half (the PASCAL VOC rule); loose uses the paper's more lenient matching. A missing post is found when the reported one is within a post height of the labelled one; unprotected edges are measured by length, within half a post height of a labelled open span." }
                            @if !data.evaluation.is_empty() {
                                table id="eval" {
                                    thead { tr {
                                        th { "Method" } th class="num" { "Precision" } th class="num" { "Recall" } th class="num" { "F1" }
                                        th class="num" { "AP" } th class="num" { "Loose precision" } th class="num" { "Loose recall" }
                                        th class="num" { "Missing posts: precision" } th class="num" { "Missing posts: recall" }
                                        th class="num" { "Unprotected edges: precision" } th class="num" { "Unprotected edges: recall" }
                                    } }
                                    tbody { @for r in &data.evaluation { tr {
                                        td { (r.name) }
                                        td class="num" { (format!("{:.3}", r.strict_precision)) }
                                        td class="num" { (format!("{:.3}", r.strict_recall)) }
                                        td class="num" { (format!("{:.3}", r.strict_f1)) }
                                        td class="num" { (format!("{:.3}", r.strict_ap)) }
                                        td class="num" { (format!("{:.3}", r.loose_precision)) }
                                        td class="num" { (format!("{:.3}", r.loose_recall)) }
                                        @for v in [r.missing_precision, r.missing_recall, r.edge_precision, r.edge_recall] {
                                            td class="num" { (v.map_or("–".to_string(), |v| format!("{v:.3}"))) }
                                        }
                                    } } }
                                }
                            }
                            @if let Some(p) = &data.pr_plot {
                                p { img class="plot" src=(url(p)) alt="Precision against recall"; }
                            }
                        }
                    }
                    section id="inputs" {
                        h2 { "Inputs and settings" }
                        @if !data.inputs.is_empty() {
                            p { strong { "Inspected: " } }
                            ul { @for i in &data.inputs { li { code { (i) } } } }
                        }
                        @if !data.model.is_empty() {
                            table { tbody { @for (k, v) in &data.model { tr { th { (k) } td { (v) } } } } }
                        }
                    }
                }
                footer { "Made by railwatch " (env!("CARGO_PKG_VERSION")) " · " (data.created) ". Automatic detection can miss things; treat this report as a pointer for a site check, not as a clearance." }
            }
        }
    }
}

fn swatch(m: Mark) -> Markup {
    let c = m.css();
    let style = match m {
        Mark::MissingPost => format!("border:3px dashed {c}"),
        Mark::UnprotectedEdge => format!("border-top:8px solid {c};margin-top:8px"),
        Mark::FloorLine => format!("border-top:4px solid {c};margin-top:9px"),
        Mark::GroundTruth => {
            format!("border:2px solid #555;outline:2px solid {c};outline-offset:-4px")
        }
        _ => format!("border:3px solid {c}"),
    };
    html! { span class="sw" style=(style) {} }
}

fn hazard_card(h: &HazardEntry) -> Markup {
    let (cls, kind) = match h.kind {
        HazardKind::UnprotectedEdge => ("edge", "Unprotected edge"),
        HazardKind::MissingPost => ("missing", "Missing post"),
    };
    let b = h.location;
    html! {
        div class={ "hazard " (cls) } {
            a href=(url(&h.annotated)) { img src=(url(&h.crop)) alt={ (kind) " " (h.label) }; }
            div { span class={ "tag " (cls) } { (h.label) } strong { (kind) } }
            div class="small" { "In " (where_text(&h.image, h.frame, h.time_s)) }
            div class="small" {
                @match h.floor {
                    Some(f) => { "On floor line " (f) " (counted from the top of the picture)" }
                    None => { "Floor line not determined" }
                }
            }
            div class="small" { (format!("At x {:.0}, y {:.0} ({:.0} × {:.0} px)", b.x, b.y, b.w, b.h)) }
        }
    }
}

fn frame_row(im: &ImageEntry) -> Markup {
    let c = im.counts;
    html! {
        tr class=(if c.hazards() > 0 { "flag" } else { "" }) {
            td { a href=(url(&im.annotated)) { img src=(url(&im.thumbnail)) alt={ "Annotated " (im.file) }; } }
            td { (where_text(&im.file, im.frame, im.time_s)) }
            td class="num" { (c.posts) }
            td class="num" { (c.missing_posts) }
            td class="num" { (c.unprotected_edges) }
            td class="small" {
                @if im.floors.is_empty() { "—" }
                @for f in &im.floors {
                    div { "Floor line " (f.floor) ": " (plural(f.posts, "post", "posts"))
                        @if f.missing_posts > 0 { ", " (plural(f.missing_posts, "missing post", "missing posts")) }
                        @if f.open_spans > 0 { ", " (plural(f.open_spans, "open edge", "open edges")) } }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::EvalRow;

    #[test]
    fn headline_reads_naturally() {
        let t = Totals {
            images: 34,
            posts: 300,
            missing_posts: 12,
            unprotected_edges: 3,
            images_with_hazards: 9,
        };
        assert_eq!(
            headline(&t, ("frame", "frames")),
            "12 missing posts and 3 unprotected edges found in 34 frames"
        );
        let t = Totals {
            images: 1,
            missing_posts: 1,
            ..Default::default()
        };
        assert_eq!(
            headline(&t, ("image", "images")),
            "1 missing post and 0 unprotected edges found in 1 image"
        );
        let t = Totals {
            images: 5,
            ..Default::default()
        };
        assert_eq!(
            headline(&t, ("frame", "frames")),
            "No missing posts or unprotected edges found in 5 frames"
        );
    }

    #[test]
    fn links_must_stay_inside_the_folder() {
        let dir = tempfile::tempdir().unwrap();
        let mut d = ReportData {
            spacing_plot: Some("../secret.png".into()),
            ..Default::default()
        };
        assert!(matches!(
            write_report(dir.path(), &d),
            Err(ReportError::Invalid { .. })
        ));
        d.spacing_plot = Some("/etc/passwd".into());
        assert!(write_report(dir.path(), &d).is_err());
        d.spacing_plot = Some("plots/spacing.png".into());
        assert!(write_report(dir.path(), &d).is_ok());
    }

    #[test]
    fn the_accuracy_table_shows_the_hazard_scores_where_there_are_some() {
        let row = |name: &str, missing: Option<f32>| EvalRow {
            name: name.into(),
            strict_precision: 0.5,
            strict_recall: 0.5,
            strict_f1: 0.5,
            strict_ap: 0.5,
            loose_precision: 0.5,
            loose_recall: 0.5,
            missing_precision: missing,
            missing_recall: missing,
            edge_precision: missing.map(|m| m / 2.0),
            edge_recall: None,
        };
        let d = ReportData {
            evaluation: vec![
                row("cascade", None),
                row("cascade + floors + spacing", Some(0.75)),
            ],
            ..Default::default()
        };
        let s = render(&d).into_string();
        assert!(s.contains("Missing posts: precision") && s.contains("Unprotected edges: recall"));
        assert!(s.contains("0.750") && s.contains("0.375"), "{s}");
        // Rows without hazard scores show dashes, one per missing figure: 4 + 1.
        assert_eq!(s.matches(">–<").count(), 5);
    }

    #[test]
    fn text_is_escaped_and_urls_encoded() {
        let d = ReportData {
            title: "<script>alert(1)</script>".into(),
            ..Default::default()
        };
        let s = render(&d).into_string();
        assert!(!s.contains("<script>"));
        assert_eq!(url("annotated/a b#1.jpg"), "annotated/a%20b%231.jpg");
    }
}
