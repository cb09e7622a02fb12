//! JPEG encoding of frames: the system's libjpeg (libjpeg-turbo's SIMD encoder, 3x the
//! speed of the pure-Rust one on a 480 x 480 frame here) when the build found it, else
//! `jpeg-encoder`. Both write baseline JPEG with the standard tables scaled to the quality
//! and 4:2:0 chroma, as libjpeg, OpenCV and Pillow write by default.

use super::FrameError;

/// The channel order of packed 3-byte pixels (ROS `bgr8` frames are encoded as they come).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Order {
    Rgb,
    Bgr,
}

/// An implementation of the encoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JpegEncoder {
    /// The system's libjpeg through `libjpeg.c` (built only when its header was found).
    Libjpeg,
    /// The `jpeg-encoder` crate.
    Rust,
}

impl JpegEncoder {
    /// The fastest this build has.
    pub fn best() -> JpegEncoder {
        if cfg!(libjpeg) {
            JpegEncoder::Libjpeg
        } else {
            JpegEncoder::Rust
        }
    }

    /// What this build can run.
    pub fn available() -> &'static [JpegEncoder] {
        if cfg!(libjpeg) {
            &[JpegEncoder::Libjpeg, JpegEncoder::Rust]
        } else {
            &[JpegEncoder::Rust]
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            JpegEncoder::Libjpeg => "libjpeg",
            JpegEncoder::Rust => "jpeg-encoder",
        }
    }
}

/// JPEG bytes of `width` x `height` packed pixels, by the best encoder this build has.
pub fn encode(
    pixels: &[u8],
    (width, height): (u32, u32),
    order: Order,
    quality: u8,
) -> Result<Vec<u8>, FrameError> {
    encode_with(JpegEncoder::best(), pixels, (width, height), order, quality)
}

/// [`encode`] by a chosen encoder (the tests and `bench` compare them).
pub fn encode_with(
    encoder: JpegEncoder,
    pixels: &[u8],
    (width, height): (u32, u32),
    order: Order,
    quality: u8,
) -> Result<Vec<u8>, FrameError> {
    let quality = quality.clamp(1, 100);
    let too_big = || FrameError::JpegSize { width, height };
    let (w, h) = (
        u16::try_from(width).map_err(|_| too_big())?,
        u16::try_from(height).map_err(|_| too_big())?,
    );
    if w == 0 || h == 0 || pixels.len() < w as usize * h as usize * 3 {
        return Err(FrameError::Empty { width, height });
    }
    match encoder {
        JpegEncoder::Libjpeg => libjpeg(pixels, (width, height), order, quality),
        JpegEncoder::Rust => {
            let mut out = Vec::with_capacity(pixels.len() / 8);
            let mut enc = jpeg_encoder::Encoder::new(&mut out, quality);
            enc.set_sampling_factor(jpeg_encoder::SamplingFactor::F_2_2);
            let color = match order {
                Order::Rgb => jpeg_encoder::ColorType::Rgb,
                Order::Bgr => jpeg_encoder::ColorType::Bgr,
            };
            enc.encode(pixels, w, h, color)?;
            Ok(out)
        }
    }
}

#[cfg(libjpeg)]
mod ffi {
    use std::ffi::{c_int, c_uchar, c_uint, c_ulong};
    unsafe extern "C" {
        pub fn sd_libjpeg_takes_bgr() -> c_int;
        pub fn sd_libjpeg_encode(
            pixels: *const c_uchar,
            width: c_uint,
            height: c_uint,
            bgr: c_int,
            quality: c_int,
            out: *mut *mut c_uchar,
            len: *mut c_ulong,
        ) -> c_int;
        pub fn sd_libjpeg_free(p: *mut c_uchar);
    }
}

#[cfg(libjpeg)]
fn libjpeg(
    pixels: &[u8],
    (width, height): (u32, u32),
    order: Order,
    quality: u8,
) -> Result<Vec<u8>, FrameError> {
    // SAFETY: plain C call; the shim takes no pointer it keeps.
    let takes_bgr = unsafe { ffi::sd_libjpeg_takes_bgr() } != 0;
    let swapped;
    let (pixels, bgr) = match order {
        Order::Bgr if !takes_bgr => {
            swapped = super::swap_red_blue(pixels.to_vec());
            (&swapped[..], false)
        }
        _ => (pixels, order == Order::Bgr),
    };
    let mut out: *mut u8 = std::ptr::null_mut();
    let mut len: std::ffi::c_ulong = 0;
    // SAFETY: `pixels` holds `width * height * 3` bytes (checked by the caller); the shim
    // reads only those, writes `out` and `len`, and catches libjpeg's errors itself.
    let status = unsafe {
        ffi::sd_libjpeg_encode(
            pixels.as_ptr(),
            width,
            height,
            bgr as std::ffi::c_int,
            quality as std::ffi::c_int,
            &mut out,
            &mut len,
        )
    };
    if status != 0 || out.is_null() {
        return Err(FrameError::Libjpeg { width, height });
    }
    // SAFETY: on success `out` is a malloc'd buffer of `len` bytes that is ours to free.
    let bytes = unsafe { std::slice::from_raw_parts(out, len as usize) }.to_vec();
    unsafe { ffi::sd_libjpeg_free(out) };
    Ok(bytes)
}

#[cfg(not(libjpeg))]
fn libjpeg(_: &[u8], (width, height): (u32, u32), _: Order, _: u8) -> Result<Vec<u8>, FrameError> {
    Err(FrameError::Libjpeg { width, height })
}
