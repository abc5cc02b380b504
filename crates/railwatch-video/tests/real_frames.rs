//! Round trip of real drone frames: the 960x720 facade frames in `shared/data/drone-facade`
//! are encoded as a flight video and read back as keyframes, which must be the same
//! pictures (PSNR) in the same order. Skips when the data is absent.

use std::path::{Path, PathBuf};

use railwatch_video::{for_each_keyframe, KeyframeConfig, VideoWriter};

const FRAMES: usize = 12;
const FPS: f64 = 24.0;

fn data_dir() -> Option<PathBuf> {
    if let Ok(d) = std::env::var("RAILWATCH_DATA") {
        return Some(PathBuf::from(d));
    }
    let mut dir = Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf();
    loop {
        let cand = dir.join("shared/data");
        if cand.is_dir() {
            return Some(cand);
        }
        if !dir.pop() {
            return None;
        }
    }
}

fn psnr(a: &image::RgbImage, b: &image::RgbImage) -> f64 {
    let mse = a
        .as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(x, y)| (*x as f64 - *y as f64).powi(2))
        .sum::<f64>()
        / a.as_raw().len() as f64;
    10.0 * (255.0f64 * 255.0 / mse.max(1e-9)).log10()
}

#[test]
fn real_drone_frames_survive_encoding_and_come_back_in_order() {
    let Some(images) = data_dir()
        .map(|d| d.join("drone-facade/images"))
        .filter(|d| d.is_dir())
    else {
        eprintln!("SKIP: shared/data/drone-facade not found (set RAILWATCH_DATA)");
        return;
    };
    let mut files: Vec<PathBuf> = std::fs::read_dir(&images)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "jpg" || x == "png"))
        .collect();
    files.sort();
    files.truncate(FRAMES);
    assert!(files.len() >= 8, "too few frames in {}", images.display());
    let originals: Vec<image::RgbImage> = files
        .iter()
        .map(|f| image::open(f).unwrap().to_rgb8())
        .collect();
    let (w, h) = originals[0].dimensions();
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("flight.mp4");
    let mut wr = VideoWriter::create(&video, w & !1, h & !1, FPS).unwrap();
    let originals: Vec<image::RgbImage> = originals
        .into_iter()
        .map(|im| image::imageops::crop_imm(&im, 0, 0, w & !1, h & !1).to_image())
        .collect();
    for im in &originals {
        wr.push(im).unwrap();
    }
    wr.finish().unwrap();

    let cfg = KeyframeConfig {
        every: 1,
        every_seconds: None,
        skip_start_s: 0.0,
        skip_end_s: 0.0,
    };
    let mut n = 0;
    let summary = for_each_keyframe(&video, &cfg, |kf| {
        let i = kf.index as usize;
        let own = psnr(&kf.image, &originals[i]);
        // The right frame matches far better than its neighbours (frames differ along the sweep).
        assert!(own > 30.0, "frame {i}: PSNR {own:.1} dB");
        for j in [i.wrapping_sub(3), i + 3] {
            if let Some(other) = originals.get(j) {
                assert!(
                    own > psnr(&kf.image, other) + 3.0,
                    "frame {i} looks like frame {j}"
                );
            }
        }
        n += 1;
        Ok::<(), String>(())
    })
    .unwrap();
    assert_eq!(n, originals.len());
    assert_eq!(summary.stopped_early, None);
}
