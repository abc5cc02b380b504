//! A tiny flight through ffmpeg: video written, one labelled record per frame.

use railwatch_core::NoProgress;
use railwatch_synth::flight::flight_camera;
use railwatch_synth::{render_flight, FlightConfig};

#[test]
fn short_flight_writes_video_and_frame_labels() {
    if std::process::Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_err()
    {
        eprintln!("skipping: no ffmpeg program on PATH");
        return;
    }
    let cfg = FlightConfig {
        width: 160,
        height: 96,
        fps: 4,
        duration_s: 3.0,
        climb_s: 1.0,
        shadow_res: 256,
        ..Default::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("flight.mp4");
    let ds = render_flight(&out, &cfg, &NoProgress).unwrap();
    assert!(std::fs::metadata(&out).unwrap().len() > 0);
    assert_eq!(ds.images.len(), 12);
    assert_eq!(ds.images[5].file_name, "flight.mp4#frame=5");
    assert_eq!(ds.images[5].extra["frame"], 5);
    // Take-off: the camera starts low and climbs.
    let (c0, _) = flight_camera(&cfg, 0);
    let (c4, _) = flight_camera(&cfg, 4);
    assert!(c0.c.y < c4.c.y, "climbs: {} -> {}", c0.c.y, c4.c.y);
    let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(leftovers.len(), 1, "no temporary video left behind");
}
