//! Ctrl-C (SIGINT) during `railwatch detect`: the run stops early with a
//! non-zero exit, says how much it finished, and leaves only complete files
//! (every JSON parses, every image decodes) and no temporary files.

#![cfg(unix)]

mod common;

use std::io::Read;
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use common::*;

const IMAGES: u32 = 300;

fn count_files(dir: &Path) -> usize {
    std::fs::read_dir(dir)
        .map(|d| d.flatten().filter(|e| e.path().is_file()).count())
        .unwrap_or(0)
}

fn files_under(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out
}

#[test]
fn sigint_leaves_complete_outputs_and_says_what_was_finished() {
    let model = trained_model();
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("flight");
    std::fs::create_dir(&input).unwrap();
    for i in 0..IMAGES {
        textured(320, 240, i)
            .save(input.join(format!("f{i:04}.png")))
            .unwrap();
    }
    let out = dir.path().join("out");
    let mut child = railwatch()
        .args(["--threads", "1", "detect", "--model"])
        .arg(model)
        .args(["--detector", "svm", "--out"])
        .arg(&out)
        .arg(&input)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Drain stderr while waiting, so that the child never blocks on a full pipe.
    let mut err_pipe = child.stderr.take().unwrap();
    let err_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = err_pipe.read_to_string(&mut s);
        s
    });

    // Interrupt once a few images are annotated (the run takes far longer than that).
    let annotated = out.join("annotated");
    let deadline = Instant::now() + Duration::from_secs(120);
    while count_files(&annotated) < 3 {
        assert!(
            child.try_wait().unwrap().is_none(),
            "detect ended before it could be interrupted"
        );
        assert!(Instant::now() < deadline, "no annotated image after 120 s");
        std::thread::sleep(Duration::from_millis(20));
    }
    let killed = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let status = child.wait().unwrap();
    let mut stdout = String::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut stdout)
        .unwrap();
    let err = err_reader.join().unwrap();
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(
        status.code(),
        Some(1),
        "interrupted run exits 1; stderr:\n{err}"
    );

    // It says how many images it finished, and that many are in the results.
    let line = err
        .lines()
        .find(|l| l.contains("images finished and written"))
        .unwrap_or_else(|| panic!("no summary of what was finished:\n{err}"));
    let finished: u64 = line
        .split_whitespace()
        .find_map(|w| w.parse().ok())
        .expect("a count");
    assert!(
        finished >= 3 && finished < u64::from(IMAGES),
        "finished {finished} of {IMAGES}"
    );
    let insp: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("inspection.json")).unwrap()).unwrap();
    assert_eq!(insp["cancelled"], true);
    assert_eq!(insp["summary"]["images"], finished);
    assert_eq!(insp["images"].as_array().unwrap().len() as u64, finished);
    let dets: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("detections.json")).unwrap()).unwrap();
    assert!(dets.is_array());

    // Every file present is complete; none is a leftover temporary.
    assert_eq!(temporary_files(&out), Vec::<std::path::PathBuf>::new());
    assert_eq!(
        count_files(&annotated) as u64,
        finished,
        "one annotated image each"
    );
    for f in files_under(&out) {
        match f.extension().and_then(|e| e.to_str()) {
            Some("json") => {
                serde_json::from_slice::<serde_json::Value>(&std::fs::read(&f).unwrap())
                    .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
            }
            Some("jpg" | "png") => {
                // load_rgb also refuses a JPEG cut before its end marker.
                railwatch::core::image_io::load_rgb(&f, &Default::default())
                    .unwrap_or_else(|e| panic!("{e}"));
            }
            Some("html") => {
                let t = std::fs::read_to_string(&f).unwrap();
                assert!(
                    t.trim_end().ends_with("</html>"),
                    "{} complete",
                    f.display()
                );
            }
            _ => {}
        }
    }
    // The inputs are untouched.
    assert_eq!(count_files(&input), IMAGES as usize);
}
