//! The pinhole camera: intrinsics `K`, world-to-camera rotation `R`, centre `C`.
//!
//! World frame: `x` along the main facade, `y` up, `z` out of the facade toward
//! the camera (the facade is the plane `z = 0`, the building is at `z < 0`).
//! Camera frame: `x` right, `y` down, `z` forward, so `p ~ K R (X - C)` is the
//! usual computer-vision projection. This module does no rasterising.

use serde_json::{json, Value};

use crate::math::{v3, M3, V3};

/// A pinhole camera.
#[derive(Debug, Clone, Copy)]
pub struct Camera {
    /// Focal length in pixels (square pixels, no skew).
    pub f: f32,
    /// Principal point.
    pub cx: f32,
    pub cy: f32,
    /// World-to-camera rotation (rows are the camera axes in world coordinates).
    pub r: M3,
    /// Camera centre in world coordinates.
    pub c: V3,
    pub width: u32,
    pub height: u32,
}

/// Nearest depth drawn, metres.
pub const NEAR: f32 = 0.15;

impl Camera {
    /// A camera at `c` looking along yaw/pitch/roll (radians).
    ///
    /// Yaw 0 looks straight at the facade (along `-z`); positive yaw turns the
    /// view toward `+x`; positive pitch looks up; roll turns the image clockwise.
    pub fn look(
        c: V3,
        yaw: f32,
        pitch: f32,
        roll: f32,
        hfov: f32,
        width: u32,
        height: u32,
    ) -> Self {
        let fwd = v3(
            yaw.sin() * pitch.cos(),
            pitch.sin(),
            -yaw.cos() * pitch.cos(),
        );
        let right0 = fwd.cross(v3(0.0, 1.0, 0.0)).norm();
        let down0 = fwd.cross(right0).norm();
        let (s, co) = roll.sin_cos();
        let right = right0 * co + down0 * s;
        let down = down0 * co - right0 * s;
        let f = 0.5 * width as f32 / (0.5 * hfov).tan();
        Camera {
            f,
            cx: 0.5 * width as f32,
            cy: 0.5 * height as f32,
            r: M3::from_rows(right, down, fwd),
            c,
            width,
            height,
        }
    }

    /// The forward (optical axis) direction in world coordinates.
    pub fn forward(&self) -> V3 {
        self.r.r[2]
    }

    /// World point to camera coordinates.
    pub fn to_cam(&self, p: V3) -> V3 {
        self.r.mul_v(p - self.c)
    }

    /// Camera coordinates to pixel (no depth check).
    pub fn cam_to_px(&self, q: V3) -> (f32, f32) {
        (self.f * q.x / q.z + self.cx, self.f * q.y / q.z + self.cy)
    }

    /// Projects a world point: `(x, y, depth)`, `None` behind the near plane.
    pub fn project(&self, p: V3) -> Option<(f32, f32, f32)> {
        let q = self.to_cam(p);
        (q.z > NEAR).then(|| {
            let (x, y) = self.cam_to_px(q);
            (x, y, q.z)
        })
    }

    /// The image of the direction `d` (a vanishing point), homogeneous.
    pub fn vanishing(&self, d: V3) -> [f64; 3] {
        let q = self.r.mul_v(d);
        let h = [
            (self.f * q.x + self.cx * q.z) as f64,
            (self.f * q.y + self.cy * q.z) as f64,
            q.z as f64,
        ];
        let n = (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt().max(1e-12);
        [h[0] / n, h[1] / n, h[2] / n]
    }

    /// `{"K", "R", "C"}` as written to the record's `camera` field.
    pub fn to_json(&self) -> Value {
        let k = [
            [self.f as f64, 0.0, self.cx as f64],
            [0.0, self.f as f64, self.cy as f64],
            [0.0, 0.0, 1.0],
        ];
        json!({"K": k, "R": self.r.to_rows(), "C": [self.c.x as f64, self.c.y as f64, self.c.z as f64]})
    }
}
