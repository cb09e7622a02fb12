//! One camera's MP4 file of a LeRobot export: H.264 (constrained baseline, yuv420p) from
//! Cisco's OpenH264, in an MP4 written by the `mp4` crate, one sample per data row.
//!
//! H.264 rather than AV1: every decoder LeRobot uses (PyAV's FFmpeg, torchcodec) and every
//! browser plays it, OpenH264 builds from source with the crate (no system library), and a
//! baseline stream has no B-frames, so a sample's decode time is its presentation time and
//! a seek lands on exactly the frame asked for.

use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use openh264::encoder::{
    BitRate, Encoder, EncoderConfig, FrameRate, FrameType, IntraFramePeriod, QpRange,
    RateControlMode, UsageType, VuiConfig,
};
use openh264::formats::{RgbSliceU8, YUVBuffer};
use openh264::OpenH264API;

use super::LeRobotError;

/// MP4 ticks per video frame: the track's timescale is `fps * TICKS_PER_FRAME` (12800 at
/// 50 fps, as FFmpeg writes), so every frame's time is exact.
const TICKS_PER_FRAME: u32 = 256;

/// How the video is encoded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VideoOptions {
    /// The quantiser OpenH264 keeps within `qp..=qp + 4` (0 best, 51 worst).
    pub qp: u8,
    /// Frames from one key frame to the next: a random access decodes at most this many.
    pub gop: u32,
}

impl Default for VideoOptions {
    /// qp 24 (about 40 dB on camera frames) and a key frame every 0.2 s at 50 fps.
    fn default() -> Self {
        VideoOptions { qp: 24, gop: 10 }
    }
}

/// A run of an episode's frames encoded: the H.264 samples spooled to a file beside the
/// export, so runs encode in parallel and are muxed into the chunk files afterwards, in
/// order. A run starts on a key frame and spans whole groups of pictures, so consecutive
/// runs join into the stream one encoder would have written.
pub struct EncodedRun {
    spool: PathBuf,
    /// Per frame: its sample's bytes and whether it is a key frame.
    samples: Vec<(u32, bool)>,
    parameter_sets: (Vec<u8>, Vec<u8>),
    pub width: u32,
    pub height: u32,
}

impl EncodedRun {
    /// The bytes its samples take in an MP4.
    pub fn bytes(&self) -> u64 {
        self.samples.iter().map(|(n, _)| *n as u64).sum()
    }
}

/// Encodes a run of frames, the first a key frame.
pub struct RunEncoder {
    spool_path: PathBuf,
    spool: BufWriter<File>,
    width: usize,
    height: usize,
    encoder: Encoder,
    yuv: YUVBuffer,
    samples: Vec<(u32, bool)>,
    parameter_sets: Option<(Vec<u8>, Vec<u8>)>,
}

impl RunEncoder {
    /// Starts encoding `width x height` RGB frames (both even) at `fps`, spooled to `spool`.
    pub fn create(
        spool: &Path,
        width: u32,
        height: u32,
        fps: u32,
        options: VideoOptions,
    ) -> Result<Self, LeRobotError> {
        if !width.is_multiple_of(2) || !height.is_multiple_of(2) || width == 0 || height == 0 {
            return Err(LeRobotError::Invalid {
                path: spool.to_path_buf(),
                reason: format!("a yuv420p video needs even sides, not {width} x {height}"),
            });
        }
        let config = EncoderConfig::new()
            .rate_control_mode(RateControlMode::Quality)
            // The ceiling of quality mode: the quantiser decides, not the rate.
            .bitrate(BitRate::from_bps(50_000_000))
            .qp(QpRange::new(
                options.qp,
                options.qp.saturating_add(4).min(51),
            ))
            // Every row needs its frame: the encoder may not drop one to save bits.
            .skip_frames(false)
            .max_frame_rate(FrameRate::from_hz(fps as f32))
            .usage_type(UsageType::CameraVideoRealTime)
            .intra_frame_period(IntraFramePeriod::from_num_frames(options.gop.max(1)))
            // BT.601, limited range: what OpenH264's RGB conversion writes and what FFmpeg
            // assumes of an untagged stream.
            .vui(VuiConfig::bt601());
        let mut encoder = Encoder::with_api_config(OpenH264API::from_source(), config)
            .map_err(|e| video_error(spool, &e))?;
        // OpenH264 prints its notes to stderr (one warning at initialisation, that quality
        // mode without frame skipping does not hold a bit rate): they go to `tracing`.
        let mut callback: openh264_sys2::WelsTraceCallback = Some(openh264_note);
        // SAFETY: the encoder copies the function pointer out of the option before it
        // returns; the callback only reads the NUL-terminated line it is handed.
        unsafe {
            encoder.raw_api().set_option(
                openh264_sys2::ENCODER_OPTION_TRACE_CALLBACK,
                (&raw mut callback).cast(),
            );
        }
        let file = File::create(spool).map_err(LeRobotError::io(spool))?;
        Ok(RunEncoder {
            spool_path: spool.to_path_buf(),
            spool: BufWriter::new(file),
            width: width as usize,
            height: height as usize,
            encoder,
            yuv: YUVBuffer::new(width as usize, height as usize),
            samples: Vec::new(),
            parameter_sets: None,
        })
    }

    /// Appends one RGB frame (`width * height * 3` bytes).
    pub fn push(&mut self, rgb: &[u8]) -> Result<(), LeRobotError> {
        let index = self.samples.len();
        if rgb.len() != self.width * self.height * 3 {
            return Err(self.invalid(format!(
                "frame {index} holds {} bytes, not {} x {} RGB",
                rgb.len(),
                self.width,
                self.height
            )));
        }
        self.yuv
            .read_rgb8(RgbSliceU8::new(rgb, (self.width, self.height)));
        let stream = self
            .encoder
            .encode(&self.yuv)
            .map_err(|e| video_error(&self.spool_path, &e))?;
        let frame_type = stream.frame_type();
        let (mut sps, mut pps) = (None, None);
        let mut sample = Vec::new();
        for l in 0..stream.num_layers() {
            let Some(layer) = stream.layer(l) else {
                continue;
            };
            for i in 0..layer.nal_count() {
                let Some(nal) = layer.nal_unit(i).map(strip_start_code) else {
                    continue;
                };
                match nal.first().map(|b| b & 0x1f) {
                    None => {}
                    Some(7) => sps = Some(nal.to_vec()),
                    Some(8) => pps = Some(nal.to_vec()),
                    // MP4 holds NAL units length-prefixed, not behind start codes.
                    Some(_) => {
                        sample.extend_from_slice(&(nal.len() as u32).to_be_bytes());
                        sample.extend_from_slice(nal);
                    }
                }
            }
        }
        if sample.is_empty() {
            return Err(self.invalid(format!(
                "the encoder gave no picture for frame {index} ({frame_type:?})"
            )));
        }
        match (&self.parameter_sets, sps, pps) {
            (None, Some(s), Some(p)) => self.parameter_sets = Some((s, p)),
            (None, _, _) => {
                return Err(self.invalid("the first frame carries no SPS and PPS".into()))
            }
            // Later key frames repeat the same sets (constant ids); a change could not be
            // described by the track's one `avcC`.
            (Some((s0, p0)), s, p) => {
                if s.is_some_and(|s| s != *s0) || p.is_some_and(|p| p != *p0) {
                    return Err(self.invalid(format!(
                        "frame {index}: the encoder changed its parameter sets"
                    )));
                }
            }
        }
        self.spool
            .write_all(&sample)
            .map_err(LeRobotError::io(&self.spool_path))?;
        let key = matches!(frame_type, FrameType::IDR | FrameType::I);
        self.samples.push((sample.len() as u32, key));
        Ok(())
    }

    fn invalid(&self, reason: String) -> LeRobotError {
        LeRobotError::Invalid {
            path: self.spool_path.clone(),
            reason,
        }
    }

    pub fn finish(mut self) -> Result<EncodedRun, LeRobotError> {
        self.spool
            .flush()
            .map_err(LeRobotError::io(&self.spool_path))?;
        let Some(parameter_sets) = self.parameter_sets.take() else {
            return Err(self.invalid("a run with no frames".into()));
        };
        Ok(EncodedRun {
            spool: self.spool_path,
            samples: self.samples,
            parameter_sets,
            width: self.width as u32,
            height: self.height as u32,
        })
    }
}

/// `videos/<key>/chunk-*/file-*.mp4`: episodes appended whole, a new file when the current
/// one would pass the size limit (LeRobot's rule).
pub struct VideoFiles {
    root: PathBuf,
    key: String,
    fps: u32,
    limit: u64,
    at: (u64, u64),
    open: Option<OpenVideo>,
    pub bytes: u64,
}

struct OpenVideo {
    path: PathBuf,
    mp4: mp4::Mp4Writer<BufWriter<File>>,
    parameter_sets: (Vec<u8>, Vec<u8>),
    frames: u64,
    bytes: u64,
}

impl VideoFiles {
    pub fn new(root: &Path, key: &str, fps: u32, limit_bytes: u64) -> Self {
        VideoFiles {
            root: root.to_path_buf(),
            key: key.to_string(),
            fps,
            limit: limit_bytes,
            at: (0, 0),
            open: None,
            bytes: 0,
        }
    }

    /// Appends an episode, its runs in order (and removes their spools); gives its file
    /// and its span of seconds in it.
    pub fn append(
        &mut self,
        runs: Vec<EncodedRun>,
    ) -> Result<((u64, u64), f64, f64), LeRobotError> {
        let Some(first) = runs.first() else {
            return Err(LeRobotError::Invalid {
                path: self.root.clone(),
                reason: "an episode with no video".into(),
            });
        };
        if let Some(other) = runs
            .iter()
            .find(|r| r.parameter_sets != first.parameter_sets)
        {
            return Err(LeRobotError::Invalid {
                path: other.spool.clone(),
                reason: "the encoder's parameter sets differ between runs of one episode".into(),
            });
        }
        let bytes: u64 = runs.iter().map(EncodedRun::bytes).sum();
        let fits = self.open.as_ref().is_some_and(|o| {
            o.parameter_sets == first.parameter_sets && o.bytes + bytes < self.limit
        });
        if !fits && self.open.is_some() {
            self.close()?;
            self.at = super::features::next_file(self.at);
        }
        if self.open.is_none() {
            self.open = Some(self.start(first)?);
        }
        let Some(open) = self.open.as_mut() else {
            return Err(LeRobotError::Invalid {
                path: self.root.clone(),
                reason: "no video file open".into(),
            });
        };
        let from = open.frames as f64 / self.fps as f64;
        for run in &runs {
            let mut spool = std::io::BufReader::new(
                File::open(&run.spool).map_err(LeRobotError::io(&run.spool))?,
            );
            for (len, key) in &run.samples {
                let mut bytes = vec![0u8; *len as usize];
                spool
                    .read_exact(&mut bytes)
                    .map_err(LeRobotError::io(&run.spool))?;
                let sample = mp4::Mp4Sample {
                    start_time: open.frames * TICKS_PER_FRAME as u64,
                    duration: TICKS_PER_FRAME,
                    rendering_offset: 0,
                    is_sync: *key,
                    bytes: bytes::Bytes::from(bytes),
                };
                open.mp4
                    .write_sample(1, &sample)
                    .map_err(|e| mp4_error(&open.path, e))?;
                open.frames += 1;
                open.bytes += *len as u64;
            }
            drop(spool);
            std::fs::remove_file(&run.spool).map_err(LeRobotError::io(&run.spool))?;
        }
        let to = open.frames as f64 / self.fps as f64;
        Ok((self.at, from, to))
    }

    fn start(&self, episode: &EncodedRun) -> Result<OpenVideo, LeRobotError> {
        let path = self.root.join(super::features::chunked(
            &format!("videos/{}", self.key),
            self.at.0,
            self.at.1,
            "mp4",
        ));
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(LeRobotError::io(dir))?;
        }
        let file = File::create(&path).map_err(LeRobotError::io(&path))?;
        let brand = |s: &str| s.parse::<mp4::FourCC>().map_err(|e| mp4_error(&path, e));
        let config = mp4::Mp4Config {
            major_brand: brand("isom")?,
            minor_version: 512,
            compatible_brands: vec![
                brand("isom")?,
                brand("iso2")?,
                brand("avc1")?,
                brand("mp41")?,
            ],
            timescale: 1000,
        };
        let mut mp4 = mp4::Mp4Writer::write_start(BufWriter::new(file), &config)
            .map_err(|e| mp4_error(&path, e))?;
        let (sps, pps) = episode.parameter_sets.clone();
        mp4.add_track(&mp4::TrackConfig {
            track_type: mp4::TrackType::Video,
            timescale: self.fps * TICKS_PER_FRAME,
            language: "und".into(),
            media_conf: mp4::MediaConfig::AvcConfig(mp4::AvcConfig {
                width: episode.width as u16,
                height: episode.height as u16,
                seq_param_set: sps,
                pic_param_set: pps,
            }),
        })
        .map_err(|e| mp4_error(&path, e))?;
        Ok(OpenVideo {
            path,
            mp4,
            parameter_sets: episode.parameter_sets.clone(),
            frames: 0,
            bytes: 0,
        })
    }

    /// Writes the open file's index (`moov`) and syncs it.
    pub fn close(&mut self) -> Result<(), LeRobotError> {
        let Some(mut open) = self.open.take() else {
            return Ok(());
        };
        open.mp4.write_end().map_err(|e| mp4_error(&open.path, e))?;
        let file = open
            .mp4
            .into_writer()
            .into_inner()
            .map_err(|e| LeRobotError::io(&open.path)(e.into_error()))?;
        file.sync_all().map_err(LeRobotError::io(&open.path))?;
        self.bytes += file.metadata().map_err(LeRobotError::io(&open.path))?.len();
        Ok(())
    }
}

/// OpenH264's log lines, as `tracing` debug events.
unsafe extern "C" fn openh264_note(
    _ctx: *mut std::os::raw::c_void,
    level: std::os::raw::c_int,
    line: *const std::os::raw::c_char,
) {
    if line.is_null() {
        return;
    }
    // SAFETY: OpenH264 hands a NUL-terminated string that lives for the call.
    let text = unsafe { std::ffi::CStr::from_ptr(line) }.to_string_lossy();
    tracing::debug!(target: "openh264", level, "{}", text.trim_end());
}

/// A NAL unit without its Annex B start code.
fn strip_start_code(nal: &[u8]) -> &[u8] {
    nal.strip_prefix(&[0, 0, 0, 1])
        .or_else(|| nal.strip_prefix(&[0, 0, 1]))
        .unwrap_or(nal)
}

fn video_error(path: &Path, e: &openh264::Error) -> LeRobotError {
    LeRobotError::Invalid {
        path: path.to_path_buf(),
        reason: format!("H.264 encoder: {e}"),
    }
}

fn mp4_error(path: &Path, e: mp4::Error) -> LeRobotError {
    LeRobotError::Invalid {
        path: path.to_path_buf(),
        reason: format!("MP4: {e}"),
    }
}
