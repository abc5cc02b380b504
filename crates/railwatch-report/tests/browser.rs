//! Issue 8: the report opens in a real headless browser. A small report is built from
//! made-up inspections of generated pictures; Chromium renders it; the DOM's numbers
//! must match the data (and the inspection.json written next to it), every picture
//! link must resolve to a file, and the screenshot must show a real page.
//!
//! Skips (with a message) when no `chromium` is installed.

use std::path::{Path, PathBuf};
use std::process::Command;

use image::{Rgb, RgbImage};
use railwatch_core::{BBox, Detection, DetectorKind, FloorLine, Inspection, Point, Removed, Stage};
use railwatch_report::{EvalRow, ReportBuilder, REPORT_FILE};

const W: u32 = 800;
const H: u32 = 500;
const SLAB_Y: f32 = 330.0;
const POST_H: f32 = 70.0;
const POST_W: f32 = 10.0;
const GAP: f32 = 60.0;

fn chromium() -> Option<PathBuf> {
    ["chromium", "chromium-browser", "google-chrome"]
        .iter()
        .find_map(|name| {
            Command::new(name)
                .arg("--version")
                .output()
                .ok()
                .filter(|o| o.status.success())
                .map(|_| PathBuf::from(name))
        })
}

/// A facade: sky, a concrete slab, posts every GAP px except at `missing` slots, and no
/// guardrail at all right of `open_from` (when given).
fn scene(missing: &[usize], open_from: Option<usize>, shade: u8) -> (RgbImage, Inspection) {
    let mut img = RgbImage::from_fn(W, H, |_, y| {
        if (y as f32) < SLAB_Y {
            Rgb([150, 185, 220 - shade / 4])
        } else if (y as f32) < SLAB_Y + 25.0 {
            Rgb([170, 170, 165])
        } else {
            Rgb([70, 65, 60])
        }
    });
    let mut insp = Inspection {
        file: format!("site/frame_{shade:03}.jpg"),
        width: W,
        height: H,
        ..Default::default()
    };
    insp.floors.push(FloorLine::new(
        Point::new(0.0, SLAB_Y),
        Point::new(W as f32, SLAB_Y + 4.0),
        300.0,
    ));
    insp.floors.push(FloorLine::new(
        Point::new(0.0, 60.0),
        Point::new(W as f32, 62.0),
        200.0,
    ));
    let slots = ((W as f32 - 60.0) / GAP) as usize;
    for k in 0..slots {
        let x = 40.0 + k as f32 * GAP;
        let b = BBox::new(x, SLAB_Y - POST_H, POST_W, POST_H);
        if open_from.is_some_and(|o| k >= o) {
            continue;
        }
        if missing.contains(&k) {
            insp.missing_posts.push(b);
            continue;
        }
        for yy in b.y as u32..(b.y + b.h) as u32 {
            for xx in b.x as u32..(b.x + b.w) as u32 {
                img.put_pixel(xx, yy, Rgb([200, 40, 30]));
            }
        }
        insp.detections.push(Detection {
            stage: Stage::Spacing,
            ..Detection::new(b, 2.0, DetectorKind::Cascade)
        });
    }
    if let Some(o) = open_from {
        let x0 = 40.0 + o as f32 * GAP - GAP / 2.0;
        insp.unprotected_edges.push([
            Point::new(x0, SLAB_Y + 2.0),
            Point::new(W as f32 - 10.0, SLAB_Y + 4.0),
        ]);
    }
    insp.removed.push(Removed {
        detection: Detection::new(
            BBox::new(300.0, 150.0, POST_W, POST_H),
            0.4,
            DetectorKind::Cascade,
        ),
        removed_by: Stage::Floors,
    });
    insp.removed.push(Removed {
        detection: Detection::new(
            BBox::new(40.0 + 2.5 * GAP, SLAB_Y - POST_H, POST_W, POST_H),
            0.3,
            DetectorKind::Cascade,
        ),
        removed_by: Stage::Spacing,
    });
    (img, insp)
}

/// The number inside the element with `id` in the dumped DOM.
fn number_by_id(dom: &str, id: &str) -> usize {
    let key = format!("id=\"{id}\">");
    let start = dom.find(&key).unwrap_or_else(|| panic!("no #{id} in DOM")) + key.len();
    let digits: String = dom[start..]
        .chars()
        .take_while(|c| c.is_ascii_digit())
        .collect();
    digits
        .parse()
        .unwrap_or_else(|_| panic!("#{id} holds no number"))
}

/// Every value of `attr="..."` in the DOM.
fn attr_values(dom: &str, attr: &str) -> Vec<String> {
    let key = format!(" {attr}=\"");
    let mut out = vec![];
    let mut rest = dom;
    while let Some(i) = rest.find(&key) {
        rest = &rest[i + key.len()..];
        if let Some(j) = rest.find('"') {
            out.push(rest[..j].to_string());
            rest = &rest[j..];
        }
    }
    out
}

fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = vec![];
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 2 < b.len() {
            if let Ok(v) = u8::from_str_radix(&s[i + 1..i + 3], 16) {
                out.push(v);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

fn run_chromium(bin: &Path, profile: &Path, extra: &[String], page: &Path) -> std::process::Output {
    let mut cmd = Command::new("timeout");
    cmd.arg("120").arg(bin);
    cmd.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--hide-scrollbars",
    ]);
    cmd.arg(format!("--user-data-dir={}", profile.display()));
    cmd.args(extra);
    cmd.arg(format!("file://{}", page.display()));
    cmd.output().expect("run chromium")
}

#[test]
fn report_renders_in_headless_chromium_with_the_right_numbers() {
    let Some(bin) = chromium() else {
        eprintln!("SKIP: chromium not installed (Debian package `chromium`); the browser test did not run");
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("report");
    let mut b = ReportBuilder::new(&out, "Tower B, east facade", "2026-12-12 20:00 UTC");
    let scenes = [
        scene(&[4], Some(9), 10),
        scene(&[], None, 40),
        scene(&[2, 6], None, 80),
    ];
    let mut inspections = vec![];
    for (k, (img, mut insp)) in scenes.into_iter().enumerate() {
        insp.frame = Some(100 * (k as u64 + 3));
        insp.time_s = Some(insp.frame.unwrap() as f64 / 30.0);
        insp.file = format!("flight one.mp4#frame={}", insp.frame.unwrap());
        let gt: Vec<BBox> = insp.detections.iter().map(|d| d.bbox).collect();
        b.add_image(&insp, &img, Some(&gt)).unwrap();
        inspections.push(insp);
    }
    let gaps: Vec<f32> = (0..60)
        .map(|i| 1.0 + 0.05 * ((i as f32).sin()))
        .chain([2.0, 2.05, 1.95])
        .collect();
    b.spacing_plot(&gaps, &[(0.95, 1.0, 0.04), (0.05, 2.0, 0.05)])
        .unwrap();
    b.pr_plot(&[(
        "cascade + floors + spacing".into(),
        vec![(0.0, 1.0), (0.5, 0.95), (0.8, 0.8), (0.9, 0.5)],
    )])
    .unwrap();
    let d = b.data_mut();
    d.inputs.push("flight one.mp4".into());
    d.model
        .push(("Detector".into(), "boosted cascade, 8 stages".into()));
    d.evaluation.push(EvalRow {
        name: "cascade + floors + spacing".into(),
        strict_precision: 0.91,
        strict_recall: 0.84,
        strict_f1: 0.874,
        strict_ap: 0.86,
        loose_precision: 0.95,
        loose_recall: 0.9,
        missing_precision: Some(0.625),
        missing_recall: Some(0.5),
        edge_precision: None,
        edge_recall: None,
    });
    d.notes
        .push("The video ended early at frame 1234 (truncated file).".into());
    let want = b.data().totals();
    railwatch_core::fsutil::write_json_atomic(&out.join("inspection.json"), &inspections).unwrap();
    let page = b.finish().unwrap();
    assert_eq!(page, out.join(REPORT_FILE));

    let profile = tmp.path().join("profile");
    let dom_out = run_chromium(&bin, &profile, &["--dump-dom".into()], &page);
    assert!(
        dom_out.status.success(),
        "chromium --dump-dom failed: {}",
        String::from_utf8_lossy(&dom_out.stderr)
    );
    let dom = String::from_utf8_lossy(&dom_out.stdout).into_owned();

    // Numbers in the page = numbers in the data = numbers in inspection.json.
    let json: Vec<Inspection> =
        serde_json::from_slice(&std::fs::read(out.join("inspection.json")).unwrap()).unwrap();
    let posts: usize = json.iter().map(|i| i.detections.len()).sum();
    let missing: usize = json.iter().map(|i| i.missing_posts.len()).sum();
    let edges: usize = json.iter().map(|i| i.unprotected_edges.len()).sum();
    let flagged = json
        .iter()
        .filter(|i| !i.missing_posts.is_empty() || !i.unprotected_edges.is_empty())
        .count();
    assert_eq!((missing, edges, flagged), (3, 1, 2));
    assert_eq!(number_by_id(&dom, "total-images"), json.len());
    assert_eq!(number_by_id(&dom, "total-posts"), posts);
    assert_eq!(number_by_id(&dom, "total-missing"), missing);
    assert_eq!(number_by_id(&dom, "total-edges"), edges);
    assert_eq!(number_by_id(&dom, "total-flagged"), flagged);
    assert_eq!(want.posts, posts);
    assert!(
        dom.contains("3 missing posts and 1 unprotected edge found in 3 frames"),
        "headline"
    );
    // Hazards first: the hazard list comes before the frame table.
    assert!(dom.find("id=\"hazards\"").unwrap() < dom.find("id=\"frames\"").unwrap());
    assert_eq!(dom.matches("class=\"hazard ").count(), missing + edges);

    // Every picture and link resolves to a file in the report folder; nothing remote.
    let links: Vec<String> = attr_values(&dom, "src")
        .into_iter()
        .chain(attr_values(&dom, "href"))
        .collect();
    assert_eq!(
        links.len(),
        2 * json.len() + 2 * (missing + edges) + 2,
        "links: {links:?}"
    );
    for l in &links {
        assert!(
            !l.contains("://") || l.starts_with("file://"),
            "remote link {l}"
        );
        let rel = percent_decode(l.trim_start_matches("file://"));
        let p = if Path::new(&rel).is_absolute() {
            PathBuf::from(&rel)
        } else {
            out.join(&rel)
        };
        assert!(p.is_file(), "link {l} does not resolve ({})", p.display());
    }

    let shot = tmp.path().join("shot.png");
    let s = run_chromium(
        &bin,
        &profile,
        &[
            format!("--screenshot={}", shot.display()),
            "--window-size=1280,2000".into(),
        ],
        &page,
    );
    assert!(
        s.status.success(),
        "chromium --screenshot failed: {}",
        String::from_utf8_lossy(&s.stderr)
    );
    let img = image::open(&shot).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (1280, 2000));
    let lum: Vec<f64> = img
        .pixels()
        .map(|p| (p[0] as f64 + p[1] as f64 + p[2] as f64) / 3.0)
        .collect();
    let mean = lum.iter().sum::<f64>() / lum.len() as f64;
    let var = lum.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / lum.len() as f64;
    assert!(
        var > 200.0,
        "screenshot looks blank (luma variance {var:.1})"
    );
    // The red "hazards found" banner is rendered.
    let banner = img.pixels().filter(|p| p.0 == [0xb9, 0x1c, 0x1c]).count();
    assert!(banner > 20_000, "headline banner missing ({banner} px)");
    // Keep a copy for a human to look at when asked.
    if let Ok(dir) = std::env::var("RAILWATCH_KEEP_REPORT") {
        let keep = Path::new(&dir);
        let _ = std::fs::create_dir_all(keep);
        let _ = std::fs::copy(&shot, keep.join("shot.png"));
        let _ = Command::new("cp").arg("-r").arg(&out).arg(keep).status();
    }
}
