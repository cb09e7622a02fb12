//! A picture of one window, the way a person checks it: the image history in a row, then
//! per joint the history of states (blue) and commands (orange) with the target (red) after
//! the "now" line.

use crate::joints::JOINT_COUNT;
use crate::window::{Window, WindowSpec};

const THUMB: u32 = 112;
const PLOT_W: u32 = 270;
const PLOT_H: u32 = 70;
const COLS: u32 = 4;

fn put(img: &mut image::RgbImage, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, image::Rgb(c));
    }
}

fn line(img: &mut image::RgbImage, (x0, y0): (i64, i64), (x1, y1): (i64, i64), c: [u8; 3]) {
    let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
    let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
    let (mut x, mut y, mut err) = (x0, y0, dx + dy);
    loop {
        put(img, x, y, c);
        if x == x1 && y == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

/// Renders `w` (taken under `spec`) as an RGB picture.
pub fn window_picture(w: &Window, spec: &WindowSpec) -> image::RgbImage {
    let k = spec.image_history as u32;
    let rows = (JOINT_COUNT as u32).div_ceil(COLS);
    let width = (k * THUMB).max(COLS * PLOT_W);
    let height = THUMB + 8 + rows * (PLOT_H + 6);
    let mut img = image::RgbImage::from_pixel(width, height, image::Rgb([255, 255, 255]));
    let side = spec.image_size as usize;
    if !w.images.is_empty() {
        for s in 0..k as usize {
            let px = &w.images[s * side * side * 3..(s + 1) * side * side * 3];
            for y in 0..THUMB {
                for x in 0..THUMB {
                    let (sx, sy) = (
                        x as usize * side / THUMB as usize,
                        y as usize * side / THUMB as usize,
                    );
                    let p = &px[(sy * side + sx) * 3..(sy * side + sx) * 3 + 3];
                    img.put_pixel(s as u32 * THUMB + x, y, image::Rgb([p[0], p[1], p[2]]));
                }
            }
        }
    }
    let (h, f) = (spec.history, spec.target);
    let steps = (h + f) as f64;
    for j in 0..JOINT_COUNT {
        let (ox, oy) = (
            (j as u32 % COLS) * PLOT_W,
            THUMB + 8 + (j as u32 / COLS) * (PLOT_H + 6),
        );
        let series = |v: &[f32], len: usize| {
            (0..len)
                .map(|t| v[t * JOINT_COUNT + j])
                .collect::<Vec<f32>>()
        };
        let states = series(&w.joint_state, h);
        let cmds = series(&w.joint_command_history, h);
        let target = series(&w.target, f);
        let all: Vec<f32> = states.iter().chain(&cmds).chain(&target).copied().collect();
        let lo = all.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = all.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let span = (hi - lo).max(1e-3);
        let px = |t: usize, v: f32| -> (i64, i64) {
            (
                ox as i64 + 2 + ((t as f64 / steps) * (PLOT_W - 6) as f64) as i64,
                oy as i64 + PLOT_H as i64
                    - 2
                    - (((v - lo) / span) as f64 * (PLOT_H - 4) as f64) as i64,
            )
        };
        for x in 0..PLOT_W - 2 {
            put(
                &mut img,
                (ox + x) as i64,
                (oy + PLOT_H) as i64,
                [200, 200, 200],
            );
        }
        let now = px(h, lo).0;
        for y in 0..PLOT_H {
            put(&mut img, now, (oy + y) as i64, [180, 180, 180]);
        }
        for t in 1..h {
            if !w.pad[t] {
                line(
                    &mut img,
                    px(t - 1, states[t - 1]),
                    px(t, states[t]),
                    [31, 119, 180],
                );
                line(
                    &mut img,
                    px(t - 1, cmds[t - 1]),
                    px(t, cmds[t]),
                    [255, 127, 14],
                );
            }
        }
        line(
            &mut img,
            px(h - 1, cmds[h - 1]),
            px(h, target[0]),
            [214, 39, 40],
        );
        for t in 1..f {
            line(
                &mut img,
                px(h + t - 1, target[t - 1]),
                px(h + t, target[t]),
                [214, 39, 40],
            );
        }
    }
    img
}
