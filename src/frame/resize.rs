//! Resizing frames: area averaging on an axis that shrinks, linear interpolation between
//! pixel centres on one that grows (a 512 x 384 camera frame to the stored 480 x 480 does
//! both), by `fast_image_resize`'s SIMD convolutions, one pass per axis that changes.
//!
//! `fast_image_resize` samples a filter at the source pixels' centres. Its `Box` filter so
//! gives each source pixel a weight of 0 or 1, which is area averaging only when the sizes
//! divide. [`area`] is the exact overlap of a source pixel with the output pixel's
//! footprint instead; it depends on the shrink factor, which the crate's plain `fn` filter
//! cannot take as an argument, so it reads it from [`SHRINK`], set around each pass.

use std::borrow::Cow;
use std::cell::Cell;

use fast_image_resize as fir;

use super::Rgb;

thread_local! {
    /// Source pixels per output pixel of the axis whose coefficients are being computed.
    static SHRINK: Cell<f64> = const { Cell::new(1.0) };
}

/// The overlap of a source pixel with an output pixel's footprint (`s` source pixels wide),
/// `x` output pixels between their centres, as `fast_image_resize` measures it.
fn area(x: f64) -> f64 {
    let s = SHRINK.with(Cell::get);
    let d = x * s;
    ((d + 0.5).min(s / 2.0) - (d - 0.5).max(-s / 2.0)).max(0.0)
}

/// `src` (`width` x `height` packed 3-byte pixels, any channel order) resized to `to`.
pub fn resize_packed(src: &[u8], (width, height): (u32, u32), to: (u32, u32)) -> Vec<u8> {
    let (dw, dh) = to;
    let need = width as usize * height as usize * 3;
    if width == 0 || height == 0 || dw == 0 || dh == 0 || src.len() < need {
        // Nothing to sample (or a buffer short of its size): black, never a panic.
        return vec![0; dw as usize * dh as usize * 3];
    }
    if (width, height) == to {
        return src[..need].to_vec();
    }
    let mut resizer = fir::Resizer::new();
    let mut pass = |from: &[u8], size: (u32, u32), to: (u32, u32), shrink: f64| -> Vec<u8> {
        let filter = if shrink > 1.0 {
            let area = fir::Filter::new("area", area, 1.0).expect("support 1 is valid");
            fir::FilterType::Custom(area)
        } else {
            fir::FilterType::Bilinear
        };
        let options = fir::ResizeOptions::new().resize_alg(fir::ResizeAlg::Convolution(filter));
        // The sizes were checked above and U8x3 needs no alignment: these cannot fail.
        let from = fir::images::ImageRef::new(size.0, size.1, from, fir::PixelType::U8x3)
            .expect("checked size");
        let mut out = fir::images::Image::new(to.0, to.1, fir::PixelType::U8x3);
        SHRINK.with(|s| s.set(shrink));
        resizer
            .resize(&from, &mut out, &options)
            .expect("same pixel type, checked sizes");
        SHRINK.with(|s| s.set(1.0));
        out.into_vec()
    };
    let src = &src[..need];
    let across = if dw != width {
        Cow::Owned(pass(
            src,
            (width, height),
            (dw, height),
            width as f64 / dw as f64,
        ))
    } else {
        Cow::Borrowed(src)
    };
    if dh == height {
        return across.into_owned();
    }
    pass(&across, (dw, height), (dw, dh), height as f64 / dh as f64)
}

/// [`resize_packed`] of an RGB image.
pub fn resize(img: &Rgb, width: u32, height: u32) -> Rgb {
    Rgb {
        width,
        height,
        data: resize_packed(&img.data, (img.width, img.height), (width, height)),
    }
}
