//! Evaluation and COCO parsing speed on a synthetic test set the size of a
//! drone survey: 500 images, 20 posts and 60 detections each.

use railwatch_core::{Annotation, BBox, Dataset, ImageRecord};
use railwatch_data::eval::{best_threshold, evaluate, ImageEval};
use serde_json::Map;

const IMAGES: usize = 500;
const POSTS: usize = 20;
const DETS: usize = 60;

/// A deterministic generator (SplitMix64) so the bench input is the same every run.
struct Rng(u64);

impl Rng {
    fn next_f32(&mut self) -> f32 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
    }
}

fn images() -> Vec<ImageEval> {
    let mut r = Rng(7);
    (0..IMAGES)
        .map(|_| {
            let gt: Vec<BBox> = (0..POSTS)
                .map(|k| BBox::new(40.0 * k as f32, 100.0 + 5.0 * r.next_f32(), 10.0, 40.0))
                .collect();
            let dets = (0..DETS)
                .map(|_| {
                    let x = 800.0 * r.next_f32();
                    (
                        BBox::new(x, 100.0 + 10.0 * r.next_f32(), 10.0, 40.0),
                        r.next_f32(),
                    )
                })
                .collect();
            ImageEval {
                gt,
                ignored: vec![BBox::new(0.0, 0.0, 30.0, 30.0)],
                dets,
            }
        })
        .collect()
}

fn coco_text() -> String {
    let mut ds = Dataset::new_posts();
    for (i, img) in images().iter().enumerate() {
        let id = i as u64 + 1;
        ds.images.push(ImageRecord {
            id,
            file_name: format!("frame_{i:05}.jpg"),
            width: 1920,
            height: 1080,
            extra: Map::new(),
        });
        for b in &img.gt {
            ds.annotations.push(Annotation {
                id: ds.annotations.len() as u64 + 1,
                image_id: id,
                category_id: 1,
                bbox: *b,
                area: None,
                iscrowd: false,
                ignore: false,
                extra: Map::new(),
            });
        }
    }
    serde_json::to_string(&ds).expect("serialisable")
}

#[divan::bench]
fn evaluate_500_images(b: divan::Bencher) {
    let imgs = images();
    b.bench(|| evaluate(divan::black_box(&imgs), 0.5));
}

#[divan::bench]
fn best_threshold_500_images(b: divan::Bencher) {
    let imgs = images();
    b.bench(|| best_threshold(divan::black_box(&imgs), 0.5));
}

#[divan::bench]
fn coco_parse_and_validate_10k_boxes(b: divan::Bencher) {
    let text = coco_text();
    let path = std::path::Path::new("bench.json");
    b.bench(|| {
        let mut ds = railwatch_data::coco::from_str(divan::black_box(&text), path).expect("valid");
        railwatch_data::validate::validate(&mut ds, path, false).expect("valid")
    });
}

fn main() {
    divan::main();
}
