//! A picture of a sampled trajectory against the recorded one: one panel per joint,
//! recorded in black, sampled in red.

use image::{Rgb, RgbImage};

use crate::joints::JOINT_COUNT;

const PANEL: (u32, u32) = (160, 100);
const COLS: u32 = 5;

/// `trajectory` and `target` are `[F, 20]`, time-major.
pub fn trajectories(trajectory: &[f32], target: &[f32]) -> RgbImage {
    let rows = (JOINT_COUNT as u32).div_ceil(COLS);
    let mut img = RgbImage::from_pixel(PANEL.0 * COLS, PANEL.1 * rows, Rgb([255, 255, 255]));
    let steps = target.len() / JOINT_COUNT;
    for j in 0..JOINT_COUNT {
        let (ox, oy) = ((j as u32 % COLS) * PANEL.0, (j as u32 / COLS) * PANEL.1);
        let series =
            |v: &[f32]| -> Vec<f32> { (0..steps).map(|t| v[t * JOINT_COUNT + j]).collect() };
        let (a, b) = (series(trajectory), series(target));
        let lo = a.iter().chain(&b).copied().fold(f32::INFINITY, f32::min) - 0.02;
        let hi = a
            .iter()
            .chain(&b)
            .copied()
            .fold(f32::NEG_INFINITY, f32::max)
            + 0.02;
        for x in 0..PANEL.0 {
            img.put_pixel(ox + x, oy + PANEL.1 - 1, Rgb([200, 200, 200]));
        }
        for y in 0..PANEL.1 {
            img.put_pixel(ox + PANEL.0 - 1, oy + y, Rgb([200, 200, 200]));
        }
        let point = |t: usize, v: f32| -> (f32, f32) {
            let x = 4.0 + t as f32 / (steps.max(2) - 1) as f32 * (PANEL.0 as f32 - 10.0);
            let y = 4.0 + (hi - v) / (hi - lo).max(1e-6) * (PANEL.1 as f32 - 10.0);
            (ox as f32 + x, oy as f32 + y)
        };
        for (v, color) in [(&b, Rgb([0, 0, 0])), (&a, Rgb([220, 30, 30]))] {
            for t in 1..steps {
                line(&mut img, point(t - 1, v[t - 1]), point(t, v[t]), color);
            }
        }
    }
    img
}

fn line(img: &mut RgbImage, (x0, y0): (f32, f32), (x1, y1): (f32, f32), c: Rgb<u8>) {
    let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
    for i in 0..=n {
        let f = i as f32 / n as f32;
        let (x, y) = (x0 + (x1 - x0) * f, y0 + (y1 - y0) * f);
        if x >= 0.0 && y >= 0.0 && (x as u32) < img.width() && (y as u32) < img.height() {
            img.put_pixel(x as u32, y as u32, c);
        }
    }
}
