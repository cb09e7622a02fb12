//! Training windows over a stored dataset (DESIGN §6): for a window at tick `i`, the history
//! is ticks `[i-H, i)` (joint states, commands, orientation), the newest K kept camera
//! frames at or before tick `i-1` (at their own times, not on a grid), the game state at
//! `i-1`, and the target is the commands at `[i, i+F)`. Joint data are held as contiguous `f32` columns, so a window without images
//! is a few memory copies. With `features`, each frame shown also comes as the
//! feature vector `soccerdata embed` stored for it, so a model with a frozen backbone trains
//! without decoding a pixel.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use rayon::prelude::*;

use crate::frame::{resize, Rgb};
use crate::joints::JOINT_COUNT;
use crate::recording::GameState;
use crate::rng::SplitMix;
use crate::store::embeddings::{self, Embeddings};
use crate::store::Dataset;
use crate::store::StoreError;

/// What fills the history before a recording's first tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Padding {
    /// Zeros for joints, the identity orientation, black frames (SoccerDiffusion's loader).
    Zeros,
    /// Repeat the first value.
    Edge,
}

/// How orientation is represented in a window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum OrientationRep {
    /// (x, y, z, w)
    Quaternion,
    /// Rotation vector: axis times angle.
    AxisAngle,
    RollPitch,
    /// (axis x, y, z, sin angle, cos angle): continuous, SoccerDiffusion's 5-D form.
    FiveD,
}

crate::names::named!(
    Padding,
    "padding",
    "zeros" => Padding::Zeros,
    "edge" => Padding::Edge,
);

crate::names::named!(
    OrientationRep,
    "orientation",
    "quaternion" => OrientationRep::Quaternion,
    "axis-angle" => OrientationRep::AxisAngle,
    "roll-pitch" => OrientationRep::RollPitch,
    "five-d" => OrientationRep::FiveD,
);

impl OrientationRep {
    pub fn dims(self) -> usize {
        match self {
            OrientationRep::Quaternion => 4,
            OrientationRep::AxisAngle => 3,
            OrientationRep::RollPitch => 2,
            OrientationRep::FiveD => 5,
        }
    }

    /// The representation of a unit quaternion (x, y, z, w).
    pub fn encode(self, q: [f64; 4], roll: f64, pitch: f64, out: &mut [f32]) {
        let [x, y, z, w] = if q[3] < 0.0 {
            [-q[0], -q[1], -q[2], -q[3]]
        } else {
            q
        };
        let s = (x * x + y * y + z * z).sqrt();
        let angle = 2.0 * s.atan2(w);
        let axis = if s > 1e-12 {
            [x / s, y / s, z / s]
        } else {
            [1.0, 0.0, 0.0]
        };
        match self {
            OrientationRep::Quaternion => {
                out.copy_from_slice(&[x as f32, y as f32, z as f32, w as f32])
            }
            OrientationRep::AxisAngle => out.copy_from_slice(&[
                (axis[0] * angle) as f32,
                (axis[1] * angle) as f32,
                (axis[2] * angle) as f32,
            ]),
            OrientationRep::RollPitch => out.copy_from_slice(&[roll as f32, pitch as f32]),
            OrientationRep::FiveD => out.copy_from_slice(&[
                axis[0] as f32,
                axis[1] as f32,
                axis[2] as f32,
                angle.sin() as f32,
                angle.cos() as f32,
            ]),
        }
    }
}

/// Which windows and what they hold.
#[derive(Debug, Clone, serde::Serialize)]
pub struct WindowSpec {
    /// History length in ticks (100 = 2 s at 50 Hz).
    pub history: usize,
    /// Target length in ticks (10 = 0.2 s).
    pub target: usize,
    /// Image history length in kept frames (10 = 1 s of a 10 Hz camera).
    pub image_history: usize,
    /// Ticks between consecutive windows.
    pub stride: usize,
    pub padding: Padding,
    /// Side of the square images handed out.
    pub image_size: u32,
    pub images: bool,
    /// Hand out each shown frame's stored feature vector (`soccerdata embed`), zeros where
    /// padded: every recording with frames must have them.
    pub features: bool,
    pub orientation: OrientationRep,
    /// Leave standing-still windows out (needs the dataset's still mask).
    pub skip_still: bool,
}

impl Default for WindowSpec {
    fn default() -> Self {
        WindowSpec {
            history: 100,
            target: 10,
            image_history: 10,
            stride: 1,
            padding: Padding::Zeros,
            image_size: 224,
            images: true,
            features: false,
            orientation: OrientationRep::Quaternion,
            skip_still: false,
        }
    }
}

/// One window as contiguous arrays (time-major).
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    pub recording: usize,
    /// The tick of "now" (the first target tick).
    pub tick: usize,
    pub tick_time_ns: i64,
    /// `history x 20`
    pub joint_state: Vec<f32>,
    /// `history x 20`
    pub joint_command_history: Vec<f32>,
    /// `history x dims`
    pub orientation: Vec<f32>,
    /// Per history step: true where the step lies before the recording (padding).
    pub pad: Vec<bool>,
    pub game_state: GameState,
    /// Per image step: the own time of the frame shown (the newest kept frames at or before
    /// the newest history tick, oldest first), `None` where padded.
    pub image_times_ns: Vec<Option<i64>>,
    /// `image_history x size x size x 3`, RGB (empty when images are off).
    pub images: Vec<u8>,
    /// `image_history x feature dims`: the stored features of the frames shown, zeros
    /// where padded (empty unless the spec asks for features).
    pub features: Vec<f32>,
    /// `target x 20`
    pub target: Vec<f32>,
}

/// Per recording: columns in `f32`, ready to copy.
struct Columns {
    state: Vec<f32>,
    command: Vec<f32>,
    orientation: Vec<f32>,
    ticks: usize,
}

/// Decoded, resized frames by (recording, frame), bounded in bytes.
#[derive(Default)]
struct FrameCache {
    map: HashMap<(usize, u32), Arc<Vec<u8>>>,
    order: std::collections::VecDeque<(usize, u32)>,
    bytes: usize,
}

/// Decoded frames kept in memory: 1 GiB holds about 7000 frames at 224 x 224.
const FRAME_CACHE_BYTES: usize = 1 << 30;

/// Serves windows of a dataset under one [`WindowSpec`].
pub struct Windows {
    dataset: Arc<Dataset>,
    spec: WindowSpec,
    columns: Vec<Columns>,
    /// Every window: (recording, tick).
    index: Vec<(usize, usize)>,
    cache: Mutex<FrameCache>,
    /// Per recording, its stored frame features (when the spec asks for them; `None` for a
    /// recording without frames).
    embeddings: Vec<Option<Embeddings>>,
    /// Floats per frame of those features (0 when none are handed out).
    feature_dims: usize,
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WindowError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("{dataset}: {recording} has no standing-still mask: run `soccerdata filter` first")]
    NoStillMask { dataset: PathBuf, recording: String },
    #[error(
        "{dataset}: {recording} has frames but no stored features: run `soccerdata embed` first"
    )]
    NoFeatures { dataset: PathBuf, recording: String },
    #[error(
        "{dataset}: {recording} has features of {found} floats a frame, {first} has {expected}"
    )]
    FeatureDims {
        dataset: PathBuf,
        recording: String,
        found: usize,
        first: String,
        expected: usize,
    },
    #[error("stride, history and target must be positive")]
    EmptySpec,
    #[error("no window {index} (of {count})")]
    NoWindow { index: usize, count: usize },
    #[error("{dataset}: no recording {index}")]
    NoRecording { dataset: PathBuf, index: usize },
    #[error("tick {tick} leaves no {target}-tick target in {recording} ({ticks} ticks)")]
    NoTarget {
        tick: usize,
        target: usize,
        recording: String,
        ticks: usize,
    },
}

impl Windows {
    /// Serves `dataset` under `spec`; with `skip_still`, the masks stored by
    /// `soccerdata filter` decide which windows are left out.
    pub fn new(dataset: Arc<Dataset>, spec: WindowSpec) -> Result<Self, WindowError> {
        if !spec.skip_still {
            return Self::with_still_masks(dataset, spec, None);
        }
        let names: Vec<String> = dataset
            .recordings()
            .iter()
            .map(|r| r.meta.name.clone())
            .collect();
        let stored = crate::store::still_mask::load(dataset.path(), &names)?;
        let mut masks = Vec::new();
        for (name, m) in names.iter().zip(stored) {
            masks.push(m.ok_or_else(|| WindowError::NoStillMask {
                dataset: dataset.path().to_path_buf(),
                recording: name.clone(),
            })?);
        }
        Self::with_still_masks(dataset, spec, Some(&masks))
    }

    /// Like [`new`](Self::new), leaving out windows whose tick `still[recording][tick]` marks
    /// when `spec.skip_still` is set.
    pub fn with_still_masks(
        dataset: Arc<Dataset>,
        spec: WindowSpec,
        still: Option<&[Vec<bool>]>,
    ) -> Result<Self, WindowError> {
        // A window with no target has no "now" tick either (`tick_time_ns`).
        if spec.stride == 0 || spec.history == 0 || spec.target == 0 {
            return Err(WindowError::EmptySpec);
        }
        let dims = spec.orientation.dims();
        let mut columns = Vec::new();
        let mut index = Vec::new();
        for (r, rec) in dataset.recordings().iter().enumerate() {
            let t = &rec.ticks;
            let mut c = Columns {
                state: Vec::with_capacity(t.len() * JOINT_COUNT),
                command: Vec::with_capacity(t.len() * JOINT_COUNT),
                orientation: vec![0.0; t.len() * dims],
                ticks: t.len(),
            };
            for k in 0..t.len() {
                c.state.extend(t.joint_state[k].iter().map(|&v| v as f32));
                c.command
                    .extend(t.joint_command[k].iter().map(|&v| v as f32));
                spec.orientation.encode(
                    t.orientation[k],
                    t.roll[k],
                    t.pitch[k],
                    &mut c.orientation[k * dims..(k + 1) * dims],
                );
            }
            if t.len() >= spec.target {
                let mut i = 0;
                while i + spec.target <= t.len() {
                    let skip = spec.skip_still
                        && still
                            .and_then(|s| s.get(r))
                            .and_then(|m| m.get(i))
                            .copied()
                            .unwrap_or(false);
                    if !skip {
                        index.push((r, i));
                    }
                    i += spec.stride;
                }
            }
            columns.push(c);
        }
        let embeddings = match spec.features {
            true => stored_features(&dataset)?,
            false => Vec::new(),
        };
        let feature_dims = embeddings.iter().flatten().map(|e| e.dims).next();
        Ok(Windows {
            dataset,
            spec,
            columns,
            index,
            cache: Mutex::new(FrameCache::default()),
            embeddings,
            feature_dims: feature_dims.unwrap_or(0),
        })
    }

    /// Recording `recording`'s stored frame features, when the spec asks for them and it
    /// has frames: which backbone and weights made them, to check against a model's.
    pub fn embeddings(&self, recording: usize) -> Option<&Embeddings> {
        self.embeddings.get(recording)?.as_ref()
    }

    /// Floats per frame of the features handed out (0 when none are).
    pub fn feature_dims(&self) -> usize {
        self.feature_dims
    }

    pub fn spec(&self) -> &WindowSpec {
        &self.spec
    }

    pub fn dataset(&self) -> &Dataset {
        &self.dataset
    }

    /// The shared dataset, for serving it under another spec without opening it again.
    pub fn dataset_arc(&self) -> Arc<Dataset> {
        self.dataset.clone()
    }

    /// Windows in all.
    pub fn len(&self) -> usize {
        self.index.len()
    }

    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    /// (recording, tick) of window `k`.
    pub fn position(&self, k: usize) -> Option<(usize, usize)> {
        self.index.get(k).copied()
    }

    /// Indices of the windows of the given recordings.
    pub fn of_recordings(&self, recordings: &[usize]) -> Vec<usize> {
        (0..self.index.len())
            .filter(|&k| recordings.contains(&self.index[k].0))
            .collect()
    }

    /// A deterministic split by recording: roughly `validation` of the recordings (at least
    /// one when there are two or more) are held out, chosen by a hash of their names.
    pub fn split(&self, validation: f64, seed: u64) -> (Vec<usize>, Vec<usize>) {
        let recs = self.dataset.recordings();
        let mut keyed: Vec<(u64, usize)> = recs
            .iter()
            .enumerate()
            .map(|(i, r)| {
                (
                    xxhash_rust::xxh3::xxh3_64_with_seed(r.meta.name.as_bytes(), seed),
                    i,
                )
            })
            .collect();
        keyed.sort();
        let mut n_val = (recs.len() as f64 * validation).round() as usize;
        if recs.len() >= 2 && validation > 0.0 {
            n_val = n_val.clamp(1, recs.len() - 1);
        }
        let val: Vec<usize> = keyed.iter().take(n_val).map(|k| k.1).collect();
        let train: Vec<usize> = (0..recs.len()).filter(|i| !val.contains(i)).collect();
        (train, val)
    }

    /// Window `k` of the whole index.
    pub fn get(&self, k: usize) -> Result<Window, WindowError> {
        let (r, i) = self.located(k)?;
        self.window(r, i)
    }

    /// (recording, tick) of window `k`, or the error that names the count.
    fn located(&self, k: usize) -> Result<(usize, usize), WindowError> {
        self.position(k).ok_or_else(|| WindowError::NoWindow {
            index: k,
            count: self.len(),
        })
    }

    /// The window whose "now" is tick `tick` of recording `recording`.
    pub fn window(&self, recording: usize, tick: usize) -> Result<Window, WindowError> {
        let (mut w, frames) = self.without_pixels(recording, tick)?;
        if self.spec.images {
            w.images = vec![0u8; self.image_bytes()];
            self.fill_pixels(recording, &frames, &mut w.images)?;
        }
        Ok(w)
    }

    /// Bytes of one frame as handed out.
    fn frame_bytes(&self) -> usize {
        let side = self.spec.image_size as usize;
        side * side * 3
    }

    /// Bytes of one window's frames.
    fn image_bytes(&self) -> usize {
        self.spec.image_history * self.frame_bytes()
    }

    /// Writes the frames `frames` (`None`: padding, left black) of `recording` into `out`,
    /// one window's worth.
    fn fill_pixels(
        &self,
        recording: usize,
        frames: &[Option<u32>],
        out: &mut [u8],
    ) -> Result<(), WindowError> {
        for (slot, f) in out.chunks_exact_mut(self.frame_bytes().max(1)).zip(frames) {
            if let Some(f) = f {
                slot.copy_from_slice(&self.frame(recording, *f)?);
            }
        }
        Ok(())
    }

    /// The window without its pixels, and the kept frame shown in each image step.
    fn without_pixels(
        &self,
        recording: usize,
        tick: usize,
    ) -> Result<(Window, Vec<Option<u32>>), WindowError> {
        let rec =
            self.dataset
                .recordings()
                .get(recording)
                .ok_or_else(|| WindowError::NoRecording {
                    dataset: self.dataset.path().to_path_buf(),
                    index: recording,
                })?;
        let c = &self.columns[recording];
        let spec = &self.spec;
        if tick + spec.target > c.ticks {
            return Err(WindowError::NoTarget {
                tick,
                target: spec.target,
                recording: rec.meta.name.clone(),
                ticks: c.ticks,
            });
        }
        let dims = spec.orientation.dims();
        let h = spec.history;
        let mut w = Window {
            recording,
            tick,
            tick_time_ns: rec.ticks.time_ns[tick],
            joint_state: vec![0.0; h * JOINT_COUNT],
            joint_command_history: vec![0.0; h * JOINT_COUNT],
            orientation: vec![0.0; h * dims],
            pad: vec![false; h],
            game_state: if tick == 0 {
                GameState::Unknown
            } else {
                rec.ticks.game_state[tick - 1]
            },
            image_times_ns: vec![None; spec.image_history],
            images: Vec::new(),
            features: Vec::new(),
            target: c.command[tick * JOINT_COUNT..(tick + spec.target) * JOINT_COUNT].to_vec(),
        };
        // History rows [tick - h, tick): the real part is one copy per column.
        let padded = h.saturating_sub(tick);
        let first = tick + padded - h;
        w.joint_state[padded * JOINT_COUNT..]
            .copy_from_slice(&c.state[first * JOINT_COUNT..tick * JOINT_COUNT]);
        w.joint_command_history[padded * JOINT_COUNT..]
            .copy_from_slice(&c.command[first * JOINT_COUNT..tick * JOINT_COUNT]);
        w.orientation[padded * dims..].copy_from_slice(&c.orientation[first * dims..tick * dims]);
        let mut identity = vec![0f32; dims];
        spec.orientation
            .encode([0.0, 0.0, 0.0, 1.0], 0.0, 0.0, &mut identity);
        for p in 0..padded {
            w.pad[p] = true;
            match spec.padding {
                Padding::Zeros => {
                    w.orientation[p * dims..(p + 1) * dims].copy_from_slice(&identity)
                }
                Padding::Edge => {
                    w.joint_state[p * JOINT_COUNT..(p + 1) * JOINT_COUNT]
                        .copy_from_slice(&c.state[..JOINT_COUNT]);
                    w.joint_command_history[p * JOINT_COUNT..(p + 1) * JOINT_COUNT]
                        .copy_from_slice(&c.command[..JOINT_COUNT]);
                    w.orientation[p * dims..(p + 1) * dims].copy_from_slice(&c.orientation[..dims]);
                }
            }
        }
        // The K newest kept frames at or before the newest history tick (none at tick 0),
        // oldest first, padded in front; Edge padding repeats the oldest frame shown.
        let k = spec.image_history;
        let seen = match tick {
            0 => 0,
            _ => rec.frames_until(rec.ticks.time_ns[tick - 1]),
        };
        let shown = seen.min(k);
        let mut frames: Vec<Option<u32>> = vec![None; k - shown];
        if spec.padding == Padding::Edge && shown > 0 {
            frames.fill(Some((seen - shown) as u32));
        }
        frames.extend((seen - shown..seen).map(|f| Some(f as u32)));
        for (slot, f) in w.image_times_ns.iter_mut().zip(&frames) {
            *slot = f.map(|f| rec.frame_times_ns[f as usize]);
        }
        if spec.features {
            let dims = self.feature_dims();
            w.features = vec![0f32; k * dims];
            if let Some(e) = self.embeddings(recording) {
                for (s, f) in frames.iter().enumerate() {
                    if let Some(f) = f {
                        let f = *f as usize;
                        w.features[s * dims..(s + 1) * dims]
                            .copy_from_slice(&e.features[f * dims..(f + 1) * dims]);
                    }
                }
            }
        }
        Ok((w, frames))
    }

    /// A frame decoded and resized to the spec's image size, through the cache.
    fn frame(&self, recording: usize, frame: u32) -> Result<Arc<Vec<u8>>, WindowError> {
        if let Some(px) = self
            .cache
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .map
            .get(&(recording, frame))
        {
            return Ok(px.clone());
        }
        let rgb: Rgb = self.dataset.frame_rgb(recording, frame)?;
        let side = self.spec.image_size;
        let px = Arc::new(resize(&rgb, side, side).data);
        let mut cache = self.cache.lock().unwrap_or_else(|p| p.into_inner());
        cache.bytes += px.len();
        cache.map.insert((recording, frame), px.clone());
        cache.order.push_back((recording, frame));
        while cache.bytes > FRAME_CACHE_BYTES {
            let Some(old) = cache.order.pop_front() else {
                break;
            };
            if let Some(v) = cache.map.remove(&old) {
                cache.bytes -= v.len();
            }
        }
        Ok(px)
    }

    /// Windows `ks` stacked into one batch (built in parallel). Pixels are copied from the
    /// frame cache straight into the batch, once: with ten 224 px frames a window is 1.5 MB.
    pub fn batch(&self, ks: &[usize]) -> Result<Batch, WindowError> {
        let parts: Vec<(Window, Vec<Option<u32>>)> = ks
            .par_iter()
            .map(|&k| {
                let (r, i) = self.located(k)?;
                self.without_pixels(r, i)
            })
            .collect::<Result<_, _>>()?;
        let (windows, frames): (Vec<Window>, Vec<Vec<Option<u32>>>) = parts.into_iter().unzip();
        let mut b = Batch::stack(&windows);
        if self.spec.images {
            let per = self.image_bytes();
            b.images = vec![0u8; windows.len() * per];
            b.images
                .par_chunks_mut(per.max(1))
                .zip(windows.par_iter().zip(&frames))
                .try_for_each(|(out, (w, f))| self.fill_pixels(w.recording, f, out))?;
        }
        Ok(b)
    }

    /// Shuffled batches of `indices` (every index once per pass), built ahead of time on a
    /// background thread while the caller works on the previous one.
    pub fn batches(
        self: &Arc<Self>,
        mut indices: Vec<usize>,
        batch_size: usize,
        seed: u64,
    ) -> BatchIter {
        shuffle(&mut indices, seed);
        self.batches_in_order(indices, batch_size)
    }

    /// Batches of `indices` in the order given, prefetched like [`batches`](Self::batches).
    pub fn batches_in_order(self: &Arc<Self>, indices: Vec<usize>, batch_size: usize) -> BatchIter {
        let (tx, rx) = std::sync::mpsc::sync_channel(2);
        let me = self.clone();
        let handle = std::thread::spawn(move || {
            for chunk in indices.chunks(batch_size.max(1)) {
                if tx.send(me.batch(chunk)).is_err() {
                    break;
                }
            }
        });
        BatchIter {
            rx,
            _handle: handle,
        }
    }
}

/// Every recording's stored features (`None` for one without frames), all of one width.
fn stored_features(ds: &Dataset) -> Result<Vec<Option<Embeddings>>, WindowError> {
    let mut all: Vec<Option<Embeddings>> = Vec::new();
    let mut first: Option<(String, usize)> = None;
    for (r, rec) in ds.recordings().iter().enumerate() {
        if rec.frame_times_ns.is_empty() {
            all.push(None);
            continue;
        }
        let e = embeddings::load(ds, r)?.ok_or_else(|| WindowError::NoFeatures {
            dataset: ds.path().to_path_buf(),
            recording: rec.meta.name.clone(),
        })?;
        match &first {
            Some((name, dims)) if *dims != e.dims => {
                return Err(WindowError::FeatureDims {
                    dataset: ds.path().to_path_buf(),
                    recording: rec.meta.name.clone(),
                    found: e.dims,
                    first: name.clone(),
                    expected: *dims,
                })
            }
            Some(_) => {}
            None => first = Some((rec.meta.name.clone(), e.dims)),
        }
        all.push(Some(e));
    }
    Ok(all)
}

/// `n` of `indices` (all if fewer), evenly spread over them, in order.
pub fn spread(indices: &[usize], n: usize) -> Vec<usize> {
    let n = n.min(indices.len());
    (0..n).map(|i| indices[i * indices.len() / n]).collect()
}

/// Fisher-Yates shuffle with a seeded generator: the same seed gives the same order.
pub fn shuffle(indices: &mut [usize], seed: u64) {
    let mut rng = SplitMix(seed);
    for i in (1..indices.len()).rev() {
        let j = rng.below(i as u64 + 1) as usize;
        indices.swap(i, j);
    }
}

/// `indices` in the order epoch `epoch` of a training run seeded `seed` walks them (a fresh
/// shuffle per epoch, as `soccerdata train` and the Python loader take them).
pub fn epoch_order(indices: &[usize], seed: u64, epoch: u64) -> Vec<usize> {
    let mut order = indices.to_vec();
    shuffle(&mut order, seed ^ epoch.wrapping_mul(0x9E37_79B9));
    order
}

/// Prefetched batches; see [`Windows::batches`].
pub struct BatchIter {
    rx: std::sync::mpsc::Receiver<Result<Batch, WindowError>>,
    _handle: std::thread::JoinHandle<()>,
}

impl Iterator for BatchIter {
    type Item = Result<Batch, WindowError>;
    fn next(&mut self) -> Option<Self::Item> {
        self.rx.recv().ok()
    }
}

/// Windows stacked along a leading batch axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    pub size: usize,
    /// `[size, history, 20]`
    pub joint_state: Vec<f32>,
    pub joint_command_history: Vec<f32>,
    /// `[size, history, dims]`
    pub orientation: Vec<f32>,
    /// `[size, history]`
    pub pad: Vec<bool>,
    /// `[size]`
    pub game_state: Vec<GameState>,
    /// `[size, image_history, side, side, 3]`
    pub images: Vec<u8>,
    /// `[size, image_history, feature dims]`
    pub features: Vec<f32>,
    /// `[size, image_history]`: the stamp of each frame, `None` for padding.
    pub image_times_ns: Vec<Option<i64>>,
    /// `[size, target, 20]`
    pub target: Vec<f32>,
    pub tick_time_ns: Vec<i64>,
    /// (recording, tick) of each window.
    pub positions: Vec<(usize, usize)>,
}

impl Batch {
    pub fn stack(windows: &[Window]) -> Batch {
        // Each column allocated once at its final size (with frames a batch is 100 MB).
        fn sized<T>(windows: &[Window], len: impl Fn(&Window) -> usize) -> Vec<T> {
            Vec::with_capacity(windows.iter().map(len).sum())
        }
        let n = windows.len();
        let mut b = Batch {
            size: n,
            joint_state: sized(windows, |w| w.joint_state.len()),
            joint_command_history: sized(windows, |w| w.joint_command_history.len()),
            orientation: sized(windows, |w| w.orientation.len()),
            pad: sized(windows, |w| w.pad.len()),
            game_state: Vec::with_capacity(n),
            images: sized(windows, |w| w.images.len()),
            features: sized(windows, |w| w.features.len()),
            image_times_ns: sized(windows, |w| w.image_times_ns.len()),
            target: sized(windows, |w| w.target.len()),
            tick_time_ns: Vec::with_capacity(n),
            positions: Vec::with_capacity(n),
        };
        for w in windows {
            b.joint_state.extend_from_slice(&w.joint_state);
            b.joint_command_history
                .extend_from_slice(&w.joint_command_history);
            b.orientation.extend_from_slice(&w.orientation);
            b.pad.extend_from_slice(&w.pad);
            b.game_state.push(w.game_state);
            b.images.extend_from_slice(&w.images);
            b.features.extend_from_slice(&w.features);
            b.image_times_ns.extend_from_slice(&w.image_times_ns);
            b.target.extend_from_slice(&w.target);
            b.tick_time_ns.push(w.tick_time_ns);
            b.positions.push((w.recording, w.tick));
        }
        b
    }
}

#[cfg(test)]
mod name_tests {
    #[test]
    fn an_unknown_name_lists_the_known_ones() {
        let e = "sqlit".parse::<crate::store::Format>().unwrap_err();
        assert_eq!(
            e.to_string(),
            "unknown format `sqlit` (one of: parquet, sqlite)"
        );
        assert_eq!(
            "axis-angle".parse::<crate::window::OrientationRep>().ok(),
            Some(crate::window::OrientationRep::AxisAngle)
        );
    }
}
