//! Rendering speed: one 1080p training image (default style, 4x multisampling,
//! shadow map, photometric pipeline; JPEG not included) and one 720p flight
//! frame setting (1 sample per pixel). Run with `RAYON_NUM_THREADS=1`.

use railwatch_synth::{render_sample, Split, SynthConfig};

fn main() {
    divan::main();
}

#[divan::bench(sample_count = 6, sample_size = 1, args = [0, 1, 2])]
fn image_1080p(index: u64) -> usize {
    let cfg = SynthConfig::default();
    render_sample(&cfg, Split::Train, index).annotations.len()
}

#[divan::bench(sample_count = 6, sample_size = 1)]
fn frame_720p_1spp() -> usize {
    let cfg = SynthConfig {
        width: 1280,
        height: 720,
        spp: 1,
        shadow_res: 1536,
        ..Default::default()
    };
    render_sample(&cfg, Split::Train, 0).annotations.len()
}
