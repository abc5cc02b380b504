//! Colour palettes (linear RGB) the scene sampler draws from.

use crate::rng::Rng;

pub const CONCRETE: [[f32; 3]; 4] = [
    [0.42, 0.41, 0.39],
    [0.52, 0.51, 0.48],
    [0.36, 0.36, 0.35],
    [0.47, 0.44, 0.40],
];
pub const GALVANISED: [f32; 3] = [0.46, 0.48, 0.50];
pub const SAFETY_YELLOW: [f32; 3] = [0.72, 0.52, 0.04];
pub const TIMBER: [f32; 3] = [0.45, 0.30, 0.16];
pub const PLYWOOD: [[f32; 3]; 3] = [[0.40, 0.16, 0.06], [0.55, 0.36, 0.16], [0.20, 0.12, 0.07]];
pub const HIVIS: [[f32; 3]; 3] = [[0.85, 0.30, 0.02], [0.70, 0.75, 0.05], [0.12, 0.20, 0.45]];
pub const WALL: [[f32; 3]; 5] = [
    [0.55, 0.50, 0.44],
    [0.62, 0.60, 0.58],
    [0.38, 0.18, 0.12],
    [0.50, 0.44, 0.36],
    [0.30, 0.30, 0.31],
];

/// A concrete colour with jitter.
pub fn concrete(rng: &mut Rng) -> [f32; 3] {
    let c = CONCRETE[rng.int(0, CONCRETE.len() as i64 - 1) as usize];
    rng.jitter_rgb(c, 0.12)
}

/// A random item of a palette with jitter.
pub fn pick(rng: &mut Rng, p: &[[f32; 3]], jit: f32) -> [f32; 3] {
    let c = p[rng.int(0, p.len() as i64 - 1) as usize];
    rng.jitter_rgb(c, jit)
}
