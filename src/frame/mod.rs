//! Camera frames: any recorded encoding to RGB, area-resized to the stored size, encoded.
//! The data model's frame types, shared by import (which converts), the stores (which keep
//! the bytes) and windows (which resize for the network).

mod jpeg;
mod resize;

use std::borrow::Cow;

pub use jpeg::{encode_with as encode_jpeg_with, JpegEncoder, Order};
pub use resize::{resize, resize_packed};

/// Why a frame could not be decoded or encoded.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    #[error("CompressedImage ({format}) does not decode: {source}")]
    Undecodable {
        format: String,
        source: Box<image::ImageError>,
    },
    #[error("image encoding `{0}` is not supported")]
    UnsupportedEncoding(String),
    #[error("empty {width}x{height} image")]
    Empty { width: u32, height: u32 },
    #[error("{width}x{height} {encoding} image needs step >= {min_step} and {needed} bytes, has step {step} and {len}")]
    Short {
        encoding: String,
        width: u32,
        height: u32,
        min_step: usize,
        needed: usize,
        step: u32,
        len: usize,
    },
    #[error("JPEG encoding failed: {0}")]
    Jpeg(#[from] jpeg_encoder::EncodingError),
    #[error("libjpeg could not encode a {width}x{height} image")]
    Libjpeg { width: u32, height: u32 },
    #[error("a {width}x{height} image is past JPEG's 65535 pixels a side")]
    JpegSize { width: u32, height: u32 },
}

/// The stored frame size (SoccerDiffusion's): square, 480 x 480.
pub const STORED_SIZE: u32 = 480;

/// An RGB image, 3 bytes a pixel, rows packed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rgb {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

/// A recorded frame, as the message carried it.
#[derive(Debug, Clone)]
pub enum RecordedFrame {
    Raw {
        encoding: String,
        width: u32,
        height: u32,
        step: u32,
        data: Vec<u8>,
    },
    /// `CompressedImage`: JPEG or PNG bytes.
    Compressed { format: String, data: Vec<u8> },
}

impl RecordedFrame {
    /// Decodes to RGB whatever the encoding.
    pub fn to_rgb(&self) -> Result<Rgb, FrameError> {
        match self {
            RecordedFrame::Compressed { format, data } => {
                let img =
                    image::load_from_memory(data).map_err(|source| FrameError::Undecodable {
                        format: format.clone(),
                        source: Box::new(source),
                    })?;
                let rgb = img.to_rgb8();
                Ok(Rgb {
                    width: rgb.width(),
                    height: rgb.height(),
                    data: rgb.into_raw(),
                })
            }
            RecordedFrame::Raw {
                encoding,
                width,
                height,
                step,
                data,
            } => raw_to_rgb(encoding, *width, *height, *step, data),
        }
    }

    /// The frame's pixels packed, 3 bytes each, with their size and channel order: an
    /// `rgb8` or `bgr8` frame whose rows are packed as it was recorded (no copy, no
    /// conversion: resizing and JPEG take either order), anything else decoded to RGB.
    pub fn packed(&self) -> Result<Packed<'_>, FrameError> {
        if let RecordedFrame::Raw {
            encoding,
            width,
            height,
            step,
            data,
        } = self
        {
            let order = match encoding.as_str() {
                "rgb8" => Some(Order::Rgb),
                "bgr8" => Some(Order::Bgr),
                _ => None,
            };
            if let Some(order) = order {
                let bpp = check_raw(encoding, *width, *height, *step, data.len())?;
                let len = *width as usize * *height as usize * bpp;
                if *step as usize == *width as usize * bpp {
                    return Ok(Packed {
                        pixels: Cow::Borrowed(&data[..len]),
                        size: (*width, *height),
                        order,
                    });
                }
            }
        }
        let rgb = self.to_rgb()?;
        Ok(Packed {
            pixels: Cow::Owned(rgb.data),
            size: (rgb.width, rgb.height),
            order: Order::Rgb,
        })
    }
}

/// A frame's pixels packed 3 bytes each, `size` (width, height), channels in `order`.
pub struct Packed<'a> {
    pub pixels: Cow<'a, [u8]>,
    pub size: (u32, u32),
    pub order: Order,
}

/// Converts a raw `sensor_msgs/Image` payload to packed RGB.
pub fn raw_to_rgb(
    encoding: &str,
    width: u32,
    height: u32,
    step: u32,
    data: &[u8],
) -> Result<Rgb, FrameError> {
    let bpp = check_raw(encoding, width, height, step, data.len())?;
    let (w, h, step) = (width as usize, height as usize, step as usize);
    let mut out = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        let row = &data[y * step..y * step + w * bpp];
        match encoding {
            "rgb8" => out.extend_from_slice(row),
            "bgr8" => row
                .chunks_exact(3)
                .for_each(|p| out.extend([p[2], p[1], p[0]])),
            "rgba8" => row
                .chunks_exact(4)
                .for_each(|p| out.extend([p[0], p[1], p[2]])),
            "bgra8" => row
                .chunks_exact(4)
                .for_each(|p| out.extend([p[2], p[1], p[0]])),
            "mono8" | "8UC1" => row.iter().for_each(|&v| out.extend([v, v, v])),
            _ => {
                // Two pixels in four bytes: UYVY (ROS "yuv422", "uyvy") or YUYV.
                let uyvy = matches!(encoding, "yuv422" | "uyvy");
                for (i, q) in row.chunks_exact(4).enumerate() {
                    let (u, y0, v, y1) = if uyvy {
                        (q[0], q[1], q[2], q[3])
                    } else {
                        (q[1], q[0], q[3], q[2])
                    };
                    out.extend(yuv_to_rgb(y0, u, v));
                    if 2 * i + 1 < w {
                        out.extend(yuv_to_rgb(y1, u, v));
                    }
                }
                if w % 2 == 1 && out.len() % (w * 3) != 0 {
                    out.truncate(out.len() - out.len() % (w * 3));
                }
            }
        }
    }
    Ok(Rgb {
        width,
        height,
        data: out,
    })
}

/// The bytes per pixel of a raw encoding, once its size and step fit `len` bytes.
fn check_raw(
    encoding: &str,
    width: u32,
    height: u32,
    step: u32,
    len: usize,
) -> Result<usize, FrameError> {
    let (w, h, step) = (width as usize, height as usize, step as usize);
    let bpp = match encoding {
        "rgb8" | "bgr8" => 3,
        "rgba8" | "bgra8" => 4,
        "mono8" | "8UC1" => 1,
        "yuv422" | "uyvy" | "yuv422_yuy2" | "yuyv" => 2,
        other => return Err(FrameError::UnsupportedEncoding(other.to_string())),
    };
    if w == 0 || h == 0 {
        return Err(FrameError::Empty { width, height });
    }
    if step < w * bpp || len < step * (h - 1) + w * bpp {
        return Err(FrameError::Short {
            encoding: encoding.to_string(),
            width,
            height,
            min_step: w * bpp,
            needed: step * (h - 1) + w * bpp,
            step: step as u32,
            len,
        });
    }
    Ok(bpp)
}

fn yuv_to_rgb(y: u8, u: u8, v: u8) -> [u8; 3] {
    let (y, u, v) = (y as f32, u as f32 - 128.0, v as f32 - 128.0);
    let c = |x: f32| x.round().clamp(0.0, 255.0) as u8;
    [
        c(y + 1.402 * v),
        c(y - 0.344_136 * u - 0.714_136 * v),
        c(y + 1.772 * u),
    ]
}

/// JPEG bytes of an RGB image.
pub fn encode_jpeg(img: &Rgb, quality: u8) -> Result<Vec<u8>, FrameError> {
    jpeg::encode(&img.data, (img.width, img.height), Order::Rgb, quality)
}

/// Packed 3-byte pixels with red and blue exchanged (RGB to BGR and back).
fn swap_red_blue(mut pixels: Vec<u8>) -> Vec<u8> {
    pixels.chunks_exact_mut(3).for_each(|p| p.swap(0, 2));
    pixels
}

/// How the store wants its frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameEncoding {
    Jpeg(u8),
    /// 480 x 480 x 3 bytes, row-major RGB.
    RawRgb,
}

impl FrameEncoding {
    /// One recorded frame decoded, resized to the stored size and encoded; with the camera
    /// size it came from.
    pub fn store(self, frame: &RecordedFrame) -> Result<(Vec<u8>, (u32, u32)), FrameError> {
        let Packed {
            pixels,
            size,
            order,
        } = frame.packed()?;
        let stored_size = (STORED_SIZE, STORED_SIZE);
        let stored = resize_packed(&pixels, size, stored_size);
        let bytes = match (self, order) {
            (FrameEncoding::Jpeg(q), _) => jpeg::encode(&stored, stored_size, order, q)?,
            (FrameEncoding::RawRgb, Order::Rgb) => stored,
            (FrameEncoding::RawRgb, Order::Bgr) => swap_red_blue(stored),
        };
        Ok((bytes, size))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The exact weights the resize must reproduce, per output index along one axis: the
    /// first source index and the weights from there (area overlaps or linear, in f64).
    fn axis_weights(src: usize, dst: usize) -> Vec<(usize, Vec<f32>)> {
        let scale = src as f64 / dst as f64;
        (0..dst)
            .map(|i| {
                if scale >= 1.0 {
                    // Shrinking: average the source pixels the output pixel covers, by overlap.
                    let (a, b) = (i as f64 * scale, (i + 1) as f64 * scale);
                    let first = a.floor() as usize;
                    let last = (b.ceil() as usize).min(src);
                    let w: Vec<f32> = (first..last)
                        .map(|s| ((b.min(s as f64 + 1.0) - a.max(s as f64)) / scale) as f32)
                        .collect();
                    (first, w)
                } else {
                    // Enlarging: linear interpolation between pixel centres.
                    let x = ((i as f64 + 0.5) * scale - 0.5).clamp(0.0, (src - 1) as f64);
                    let first = x.floor() as usize;
                    let f = (x - first as f64) as f32;
                    if first + 1 < src {
                        (first, vec![1.0 - f, f])
                    } else {
                        (first, vec![1.0])
                    }
                }
            })
            .collect()
    }

    #[test]
    fn encodings_agree_on_a_pixel() {
        let rgb = raw_to_rgb("rgb8", 1, 1, 3, &[10, 20, 30]).unwrap();
        assert_eq!(rgb.data, vec![10, 20, 30]);
        assert_eq!(
            raw_to_rgb("bgr8", 1, 1, 3, &[30, 20, 10]).unwrap().data,
            vec![10, 20, 30]
        );
        assert_eq!(
            raw_to_rgb("bgra8", 1, 1, 4, &[30, 20, 10, 0]).unwrap().data,
            vec![10, 20, 30]
        );
        assert_eq!(
            raw_to_rgb("mono8", 2, 1, 2, &[7, 9]).unwrap().data,
            vec![7, 7, 7, 9, 9, 9]
        );
        let grey = raw_to_rgb("uyvy", 2, 1, 4, &[128, 100, 128, 200]).unwrap();
        assert_eq!(grey.data, vec![100, 100, 100, 200, 200, 200]);
        assert!(raw_to_rgb("bayer_rggb8", 1, 1, 1, &[0]).is_err());
        assert!(raw_to_rgb("rgb8", 4, 4, 12, &[0; 10]).is_err());
    }

    #[test]
    fn area_average_when_shrinking() {
        // 4x1 -> 2x1 averages pairs; a constant image stays constant under any resize.
        let img = Rgb {
            width: 4,
            height: 1,
            data: vec![0, 0, 0, 100, 100, 100, 50, 50, 50, 50, 50, 50],
        };
        assert_eq!(resize(&img, 2, 1).data, vec![50, 50, 50, 50, 50, 50]);
        let flat = Rgb {
            width: 512,
            height: 384,
            data: vec![77; 512 * 384 * 3],
        };
        let r = resize(&flat, 480, 480);
        assert!(r.data.iter().all(|&v| v == 77));
        // Shrinking 3 -> 2: output 0 covers source [0, 1.5).
        let img = Rgb {
            width: 3,
            height: 1,
            data: vec![0, 0, 0, 90, 90, 90, 180, 180, 180],
        };
        assert_eq!(resize(&img, 2, 1).data, vec![30, 30, 30, 150, 150, 150]);
    }

    /// The separable resize equals the plain double sum over both axes' exact weights
    /// (area overlaps where an axis shrinks, linear where it grows), to within the rounding
    /// of its two passes to whole values (at most 0.5 each).
    #[test]
    fn resize_matches_the_direct_sum() {
        let mut rng = crate::rng::SplitMix(4);
        for &(sw, sh, dw, dh) in &[
            (3, 2, 2, 3),
            (7, 5, 3, 9),
            (64, 48, 60, 60),
            (5, 5, 5, 2),
            (1, 4, 3, 2),
            (512, 384, 480, 480),
            (480, 480, 224, 224),
            (1280, 720, 480, 480),
        ] {
            let data: Vec<u8> = (0..sw * sh * 3).map(|_| rng.below(256) as u8).collect();
            let img = Rgb {
                width: sw as u32,
                height: sh as u32,
                data,
            };
            let got = resize(&img, dw as u32, dh as u32);
            let (wx, wy) = (axis_weights(sw, dw), axis_weights(sh, dh));
            for (y, (fy, wys)) in wy.iter().enumerate() {
                for (x, (fx, wxs)) in wx.iter().enumerate() {
                    for c in 0..3 {
                        let mut acc = 0f64;
                        for (ky, &a) in wys.iter().enumerate() {
                            for (kx, &b) in wxs.iter().enumerate() {
                                acc += a as f64
                                    * b as f64
                                    * img.data[((fy + ky) * sw + fx + kx) * 3 + c] as f64;
                            }
                        }
                        let v = got.data[(y * dw + x) * 3 + c] as f64;
                        assert!(
                            (v - acc).abs() <= 1.05,
                            "{sw}x{sh}->{dw}x{dh} at {x},{y},{c}: {v} vs {acc}"
                        );
                    }
                }
            }
        }
    }

    /// Every JPEG encoder this build has, fed RGB or BGR, writes what an independent
    /// decoder (`image`'s) reads back close to the frame; at equal quality they are equally
    /// close and about equally large.
    #[test]
    fn jpeg_encoders_agree_on_quality_and_channel_order() {
        let (w, h) = (480u32, 480u32);
        let mut rng = crate::rng::SplitMix(9);
        let mut rgb = Vec::new();
        for y in 0..h {
            for x in 0..w {
                // Gradients, a few edges and a little noise: a camera frame's kinds of detail.
                let n = rng.below(12) as u32;
                let edge = if (x / 60 + y / 80) % 2 == 0 { 40 } else { 0 };
                rgb.extend([
                    (x * 200 / w + n + edge) as u8,
                    (y * 200 / h + n) as u8,
                    ((x + y) * 100 / (w + h) + 80 + n - edge / 2) as u8,
                ]);
            }
        }
        let bgr = swap_red_blue(rgb.clone());
        let psnr = |jpeg: &[u8]| {
            let back = image::load_from_memory(jpeg).unwrap().to_rgb8().into_raw();
            let mse = rgb
                .iter()
                .zip(&back)
                .map(|(&a, &b)| (a as f64 - b as f64).powi(2))
                .sum::<f64>()
                / rgb.len() as f64;
            10.0 * (255.0f64 * 255.0 / mse).log10()
        };
        let mut seen = Vec::new();
        for &enc in JpegEncoder::available() {
            let a = encode_jpeg_with(enc, &rgb, (w, h), Order::Rgb, 90).unwrap();
            let b = encode_jpeg_with(enc, &bgr, (w, h), Order::Bgr, 90).unwrap();
            let (pa, pb) = (psnr(&a), psnr(&b));
            assert!(pa > 36.0, "{}: {pa:.2} dB", enc.name());
            assert!(
                (pa - pb).abs() < 0.05,
                "{}: RGB {pa:.2} dB, BGR {pb:.2} dB",
                enc.name()
            );
            seen.push((enc, pa, a.len()));
        }
        if let [(a, pa, la), (b, pb, lb)] = seen[..] {
            assert!(
                (pa - pb).abs() < 0.5,
                "{} {pa:.2} dB, {} {pb:.2} dB",
                a.name(),
                b.name()
            );
            let ratio = la as f64 / lb as f64;
            assert!(
                (0.9..1.1).contains(&ratio),
                "{} {la} B, {} {lb} B",
                a.name(),
                b.name()
            );
        }
        assert!(matches!(
            encode_jpeg_with(JpegEncoder::best(), &rgb, (70_000, 1), Order::Rgb, 90),
            Err(FrameError::JpegSize { .. })
        ));
    }

    #[test]
    fn jpeg_round_trip_is_close() {
        let mut data = Vec::new();
        for y in 0..64u32 {
            for x in 0..64u32 {
                data.extend([(x * 4) as u8, (y * 4) as u8, 128]);
            }
        }
        let img = Rgb {
            width: 64,
            height: 64,
            data,
        };
        let jpeg = encode_jpeg(&img, 90).unwrap();
        let back = RecordedFrame::Compressed {
            format: "jpeg".into(),
            data: jpeg,
        }
        .to_rgb()
        .unwrap();
        let err: f64 = img
            .data
            .iter()
            .zip(&back.data)
            .map(|(a, b)| (*a as f64 - *b as f64).abs())
            .sum::<f64>()
            / img.data.len() as f64;
        assert!(err < 3.0, "mean abs error {err}");
    }
}
