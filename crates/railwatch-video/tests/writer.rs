//! VideoWriter: a real MP4 that other tools read, atomic on finish, rejects bad input.

mod common;

use common::*;
use railwatch_video::{VideoError, VideoWriter};

#[test]
fn writes_h264_mp4_that_ffprobe_reads() {
    if !have_ffmpeg_program() {
        eprintln!("SKIP: ffprobe not installed");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("out.mp4");
    make_video(&p, 30, 10.0);
    let out = std::process::Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-count_frames"])
        .args([
            "-show_entries",
            "stream=codec_name,width,height,r_frame_rate,nb_read_frames",
        ])
        .args(["-of", "default=nw=1"])
        .arg(&p)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("codec_name=h264"), "{text}");
    assert!(
        text.contains("width=160") && text.contains("height=120"),
        "{text}"
    );
    assert!(text.contains("r_frame_rate=10/1"), "{text}");
    assert!(text.contains("nb_read_frames=30"), "{text}");
    // Only the finished file remains in the folder: the temporary name was renamed.
    let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(names.len(), 1);
}

#[test]
fn dropped_writer_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("never.mp4");
    {
        let mut w = VideoWriter::create(&p, W, H, 25.0).unwrap();
        w.push(&frame(0)).unwrap();
    }
    assert!(!p.exists());
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn rejects_odd_size_bad_fps_and_wrong_frame_size() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.mp4");
    assert!(matches!(
        VideoWriter::create(&p, 161, 120, 10.0),
        Err(VideoError::InvalidInput { .. })
    ));
    assert!(matches!(
        VideoWriter::create(&p, 160, 120, 0.0),
        Err(VideoError::InvalidInput { .. })
    ));
    let mut w = VideoWriter::create(&p, W, H, 10.0).unwrap();
    let err = w.push(&image::RgbImage::new(80, 60)).unwrap_err();
    assert!(err.to_string().contains("80x60"), "{err}");
}
