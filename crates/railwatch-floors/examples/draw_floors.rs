//! Draws segments coloured by vanishing point and the floor lines on images.
//!
//! `cargo run --release -p railwatch-floors --example draw_floors -- OUT_DIR IMAGE...`
//!
//! Colours: red/green/blue = VP 0/1/2 (strongest first), grey = no VP; floors in
//! thick yellow. Output JPEGs are scaled to 800 px wide. Prints VPs and floors.

use std::path::PathBuf;

use image::Rgb;
use imageproc::drawing::draw_line_segment_mut;
use railwatch_core::image_io::{load_rgb, DecodeLimits};
use railwatch_floors::{analyze, FloorParams};

const OUT_WIDTH: u32 = 800;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out_dir = PathBuf::from(args.next().ok_or("usage: draw_floors OUT_DIR IMAGE...")?);
    std::fs::create_dir_all(&out_dir)?;
    // Optional overrides, e.g. FLOOR_PARAMS='{"floors": {"max_floors": 16}}'.
    let params: FloorParams = match std::env::var("FLOOR_PARAMS") {
        Ok(j) => serde_json::from_str(&j)?,
        Err(_) => FloorParams::default(),
    };
    for path in args.map(PathBuf::from) {
        let img = load_rgb(&path, &DecodeLimits::default())?;
        let t0 = std::time::Instant::now();
        let a = analyze(&img, &params, None)?;
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        println!(
            "{}: {} segments, {:.1} ms",
            path.display(),
            a.segments.len(),
            ms
        );
        for (i, v) in a.vanishing_points.iter().enumerate() {
            println!(
                "  vp{i} {:?} h=[{:.1}, {:.1}, {:.4}] support {:.0} px, {} segs",
                v.kind, v.vp.h[0], v.vp.h[1], v.vp.h[2], v.vp.support, v.segments
            );
        }
        for f in &a.floors {
            println!(
                "  floor ({:.1},{:.1})-({:.1},{:.1}) support {:.0}",
                f.p1.x, f.p1.y, f.p2.x, f.p2.y, f.support
            );
        }
        let s = OUT_WIDTH as f32 / img.width() as f32;
        let mut out = image::imageops::resize(
            &img,
            OUT_WIDTH,
            (img.height() as f32 * s).round() as u32,
            image::imageops::FilterType::Triangle,
        );
        // Dim the photo so the overlay reads.
        for p in out.pixels_mut() {
            p.0 = p.0.map(|c| (c as u16 * 3 / 5) as u8);
        }
        let colours = [Rgb([255, 60, 60]), Rgb([60, 255, 60]), Rgb([80, 140, 255])];
        for seg in &a.segments {
            let c = seg
                .vp
                .and_then(|k| colours.get(k).copied())
                .unwrap_or(Rgb([150, 150, 150]));
            draw_line_segment_mut(
                &mut out,
                (seg.p.x * s, seg.p.y * s),
                (seg.q.x * s, seg.q.y * s),
                c,
            );
        }
        for f in &a.floors {
            for d in -1..=1 {
                let o = d as f32;
                draw_line_segment_mut(
                    &mut out,
                    (f.p1.x * s, f.p1.y * s + o),
                    (f.p2.x * s, f.p2.y * s + o),
                    Rgb([255, 230, 0]),
                );
            }
        }
        let name = path.file_stem().and_then(|n| n.to_str()).unwrap_or("image");
        // DRAW_PNG=1 writes PNG (lossless, for close inspection) instead of JPEG.
        if std::env::var_os("DRAW_PNG").is_some() {
            let dest = out_dir.join(format!("{name}_floors.png"));
            out.save(&dest)?;
            println!("  wrote {}", dest.display());
            continue;
        }
        let dest = out_dir.join(format!("{name}_floors.jpg"));
        let mut file = std::io::BufWriter::new(std::fs::File::create(&dest)?);
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut file, 80).encode_image(&out)?;
        println!("  wrote {}", dest.display());
    }
    Ok(())
}
