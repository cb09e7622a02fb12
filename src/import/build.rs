//! From samples to resampled recordings, one per segment of the bag, as the bag streams:
//! pass one hands over samples no later message can precede ([`Sealed`]), and each 50 Hz
//! tick is made as soon as every sample at or before it is in. So memory holds the reorder
//! window and the ticks, not the recording's samples.
//!
//! A tick is the last sample at or before it of every stream (joints one by one), from the
//! origin (every synchronized stream, and every commanded joint, has started) to the end of
//! the first synchronized stream to end. The end is known only when the segment is: ticks
//! past the ends seen so far wait, and those past the final end are dropped.

use std::path::PathBuf;
use std::sync::mpsc::Sender;

use super::extract::{JointSet, Orientation, Sample, Streams};
use super::ImportError;
use crate::joints::{CANONICAL_JOINTS, JOINT_COUNT};
use crate::recording::{Counts, FrameThinning, GameState, ImportReport, Recording, Tick, TICK_HZ};
use crate::resample::grid_tick;
use crate::store::{StoreError, TickSpool};

/// Samples pass one has sealed, per stream in file order. Every later sample of segment
/// `current` is at or after `bound`; earlier segments are closed.
#[derive(Default)]
pub(super) struct Sealed {
    pub js: Vec<Sample<JointSet>>,
    pub cmd: Vec<Sample<JointSet>>,
    pub orient: Vec<Sample<Orientation>>,
    pub images: Vec<Sample<u64>>,
    pub game: Vec<Sample<GameState>>,
    pub current: usize,
    /// `None`: every segment is closed (the bag has ended).
    pub bound: Option<i64>,
}

impl Sealed {
    /// Moves out of `pending` (samples in file order) those sealed when the timeline stands
    /// at segment `current` with `bound` ([`Timeline::sealed`](crate::resample::Timeline)):
    /// those of earlier segments and those before the bound. `None`: all of them.
    pub(super) fn take_from(pending: &mut Streams, current: usize, bound: Option<i64>) -> Sealed {
        let b = bound.unwrap_or(i64::MAX);
        let sealed = |t: i64, segment: usize| bound.is_none() || segment < current || t < b;
        Sealed {
            js: split_off(&mut pending.joint_states, &sealed),
            cmd: split_off(&mut pending.joint_commands, &sealed),
            orient: split_off(&mut pending.orientation, &sealed),
            images: split_off(&mut pending.images, &sealed),
            game: split_off(&mut pending.game_state, &sealed),
            current,
            bound,
        }
    }
}

/// Moves the samples `sealed(time, segment)` picks out of `from`, both keeping file order.
fn split_off<T: Copy>(
    from: &mut Vec<Sample<T>>,
    sealed: &dyn Fn(i64, usize) -> bool,
) -> Vec<Sample<T>> {
    let mut taken = Vec::new();
    from.retain(|s| {
        let pick = sealed(s.t, s.segment);
        if pick {
            taken.push(*s);
        }
        !pick
    });
    taken
}

/// The recordings being built, one per segment seen.
pub struct Resampler {
    segments: Vec<Segment>,
    /// Segments before this one are closed and have all their ticks.
    closed: usize,
    /// Where the ticks are spooled, and how many at a time ([`TickSpool::new`]).
    spool: (Option<PathBuf>, usize),
    /// Told the ordinal of each of the first segment's kept frames, in frame order, once
    /// it is settled (until the segment closes).
    first_frames: Option<Sender<u64>>,
}

impl Resampler {
    /// Ticks spooled to a file in `dir` every `block`, or kept in memory (`None`); the
    /// first segment's kept frames told to `first_frames` as they settle.
    pub(super) fn new(
        dir: Option<PathBuf>,
        block: usize,
        first_frames: Option<Sender<u64>>,
    ) -> Resampler {
        Resampler {
            segments: Vec::new(),
            closed: 0,
            spool: (dir, block),
            first_frames,
        }
    }

    /// Segments up to `n`, new ones with their spools (the first told of its frames).
    fn grow_to(&mut self, n: usize) {
        while self.segments.len() < n {
            self.segments.push(Segment {
                ticks: TickSpool::new(self.spool.0.clone(), self.spool.1),
                frames_to: self.first_frames.take(),
                ..Segment::default()
            });
        }
    }

    /// Takes sealed samples: each segment's are sorted by time (stably, so file order breaks
    /// ties) and every tick they complete is made.
    pub(super) fn take(&mut self, mut sealed: Sealed) -> Result<(), StoreError> {
        // Pass one's samples lie in the current segment or earlier ones.
        let last = sealed.current;
        self.grow_to(last + 1);
        for segment in self.closed..=last {
            let closed = segment < sealed.current || sealed.bound.is_none();
            let bound = if closed { None } else { sealed.bound };
            let chunk = Chunk {
                js: take_segment(&mut sealed.js, segment),
                cmd: take_segment(&mut sealed.cmd, segment),
                orient: take_segment(&mut sealed.orient, segment),
                images: take_segment(&mut sealed.images, segment),
                game: take_segment(&mut sealed.game, segment),
            };
            let seg = &mut self.segments[segment];
            seg.take(chunk, bound)?;
            seg.tell_frames(closed);
        }
        self.closed = match sealed.bound {
            Some(_) => sealed.current,
            None => last + 1,
        };
        Ok(())
    }

    /// The recordings of every segment (after the bag's last samples were taken); a segment
    /// lacking a synchronized modality is reported (as an error in the list) and the others
    /// are kept. `c` holds what pass one noticed on the way. Each recording's ticks are in
    /// the spool beside it.
    pub fn recordings(
        mut self,
        c: &Streams,
        name: &str,
    ) -> Vec<Result<(Recording, TickSpool), ImportError>> {
        self.grow_to(c.timeline.as_ref().map_or(1, |t| t.segments()));
        let built = self.segments;
        let total = built.len();
        built
            .into_iter()
            .enumerate()
            .map(|(s, seg)| {
                let name = if s == 0 {
                    name.to_string()
                } else {
                    format!("{name}-seg{s}")
                };
                seg.finish(c, name, s, total)
            })
            .collect()
    }
}

/// Moves the samples of `segment` out of `all` (sorted by segment, then file order), sorted
/// by time.
fn take_segment<T>(all: &mut Vec<Sample<T>>, segment: usize) -> Vec<Sample<T>> {
    let end = all.partition_point(|s| s.segment <= segment);
    let mut v: Vec<Sample<T>> = all.drain(..end).collect();
    v.sort_by_key(|s| s.t);
    v
}

/// One segment's newly sealed samples, each stream sorted by time.
#[derive(Default)]
struct Chunk {
    js: Vec<Sample<JointSet>>,
    cmd: Vec<Sample<JointSet>>,
    orient: Vec<Sample<Orientation>>,
    images: Vec<Sample<u64>>,
    game: Vec<Sample<GameState>>,
}

/// A joint stream's running state: every joint's last value, first and last time.
#[derive(Default)]
struct Joints {
    values: [f64; JOINT_COUNT],
    first: [Option<i64>; JOINT_COUNT],
    last: [Option<i64>; JOINT_COUNT],
    /// The stream's first and last sample, any joint.
    span: Option<(i64, i64)>,
    count: u64,
    duplicates: Duplicates,
}

impl Joints {
    fn apply(&mut self, s: &Sample<JointSet>) {
        for j in 0..JOINT_COUNT {
            if s.value.present & (1 << j) != 0 {
                self.values[j] = s.value.values[j];
            }
        }
        self.times(s);
        self.span = extend(self.span, s.t);
        self.count += 1;
        self.duplicates.see(s.t);
    }

    /// The first and last times of the joints `s` names.
    fn times(&mut self, s: &Sample<JointSet>) {
        for j in 0..JOINT_COUNT {
            if s.value.present & (1 << j) != 0 {
                self.first[j].get_or_insert(s.t);
                self.last[j] = Some(s.t);
            }
        }
    }

    /// When every joint has started (the latest first), or why not.
    fn all_started(&self) -> Result<i64, usize> {
        let mut t = i64::MIN;
        for (j, first) in self.first.iter().enumerate() {
            t = t.max(first.ok_or(j)?);
        }
        Ok(t)
    }

    /// The earliest of the joints' last times (`None` until every joint has one).
    fn all_last(&self) -> Option<i64> {
        self.last
            .iter()
            .try_fold(i64::MAX, |m, l| Some(m.min((*l)?)))
    }
}

/// The times of a sorted chunk's first and last samples: all a span needs of it.
fn ends<T>(v: &[Sample<T>]) -> impl Iterator<Item = i64> + '_ {
    v.first().into_iter().chain(v.last()).map(|s| s.t)
}

/// A (first, last) span of times with a later time `t` taken in.
fn extend(span: Option<(i64, i64)>, t: i64) -> Option<(i64, i64)> {
    Some((span.map_or(t, |x| x.0), t))
}

/// Samples sharing a time with the one before them, in time order.
#[derive(Default)]
struct Duplicates {
    last: Option<i64>,
    count: u64,
}

impl Duplicates {
    fn see(&mut self, t: i64) {
        if self.last == Some(t) {
            self.count += 1;
        }
        self.last = Some(t);
    }
}

/// The camera frames kept, each at its own time: thinned over the whole segment in time
/// order (as the live engine thins from the camera's first frame), from the newest kept one
/// at or before the origin (the picture the robot had at tick 0) up to the last tick.
#[derive(Default)]
struct Frames {
    thin: FrameThinning,
    /// The newest kept frame at or before the origin (time, ordinal), and how many frames
    /// thinning left out after it.
    at_origin: Option<(i64, u64)>,
    thinned_before_origin: u64,
    /// Frames after the origin: time, ordinal, kept.
    after: Vec<(i64, u64, bool)>,
    count: u64,
    duplicates: Duplicates,
}

impl Frames {
    /// Takes the next frame in time order; `origin` is the segment's origin if known (a
    /// frame taken before it is known lies before it).
    fn take(&mut self, s: &Sample<u64>, origin: Option<i64>) {
        let keep = self.thin.keep(s.t);
        self.count += 1;
        self.duplicates.see(s.t);
        if origin.is_some_and(|t0| s.t > t0) {
            self.after.push((s.t, s.value, keep));
        } else if keep {
            self.at_origin = Some((s.t, s.value));
            self.thinned_before_origin = 0;
        } else if self.at_origin.is_some() {
            self.thinned_before_origin += 1;
        }
    }

    /// The kept frames up to `last_tick` (time, ordinal), and how many thinning left out.
    fn kept(&self, last_tick: i64) -> (Vec<(i64, u64)>, u64) {
        let after = &self.after[..self.after.partition_point(|f| f.0 <= last_tick)];
        let kept: Vec<(i64, u64)> = self
            .at_origin
            .into_iter()
            .chain(after.iter().filter(|f| f.2).map(|f| (f.0, f.1)))
            .collect();
        let left_out = after.iter().filter(|f| !f.2).count() as u64;
        (kept, self.thinned_before_origin + left_out)
    }
}

/// Each synchronized stream's first and last time once a chunk is taken too: where the
/// origin and the end are.
struct Spans {
    js: Option<(i64, i64)>,
    orient: Option<(i64, i64)>,
    cmd: Joints,
}

impl Spans {
    fn after(seg: &Segment, chunk: &Chunk) -> Spans {
        let mut cmd = Joints {
            first: seg.cmd.first,
            last: seg.cmd.last,
            ..Joints::default()
        };
        chunk.cmd.iter().for_each(|s| cmd.times(s));
        Spans {
            js: ends(&chunk.js).fold(seg.js.span, extend),
            orient: ends(&chunk.orient).fold(seg.orient_span, extend),
            cmd,
        }
    }

    /// When every synchronized stream, and every commanded joint, has started.
    fn origin(&self) -> Option<i64> {
        let cmd = self.cmd.all_started().ok()?;
        Some(self.js?.0.max(cmd).max(self.orient?.0))
    }

    /// Where the first synchronized stream ends.
    fn end(&self) -> Option<i64> {
        Some(self.js?.1.min(self.cmd.all_last()?).min(self.orient?.1))
    }
}

/// One segment's running state.
#[derive(Default)]
struct Segment {
    js: Joints,
    cmd: Joints,
    orient: Option<Orientation>,
    orient_span: Option<(i64, i64)>,
    orient_count: u64,
    orient_duplicates: Duplicates,
    /// `None` until the first game state (a tick then says `Unknown`).
    game: Option<GameState>,
    game_count: u64,
    frames: Frames,
    /// The origin, once every synchronized stream has started.
    t0: Option<i64>,
    /// The ticks made: every one whose samples are all in, some maybe past the final end.
    ticks: TickSpool,
    /// Told each kept frame's ordinal once it is settled ([`Resampler::new`]), and how
    /// far that has gone: the frame at the origin, and `frames.after`.
    frames_to: Option<Sender<u64>>,
    told: (bool, usize),
}

impl Segment {
    /// Takes a chunk of sealed samples; `bound`: later samples are at or after it (`None`:
    /// the segment is closed).
    fn take(&mut self, chunk: Chunk, bound: Option<i64>) -> Result<(), StoreError> {
        if self.t0.is_none() {
            self.t0 = Spans::after(self, &chunk).origin();
        }
        let mut at = [0usize; 5];
        if let Some(t0) = self.t0 {
            // Open: the ticks every sample of which is in. Closed: up to the end.
            let reach = match bound {
                Some(b) => b.saturating_sub(1),
                None => Spans::after(self, &chunk).end().unwrap_or(i64::MIN),
            };
            loop {
                let k = self.ticks.len() as u64;
                let t = grid_tick(t0, k, TICK_HZ);
                // The grid is strictly increasing until it saturates at the end of time.
                let later = k == 0 || t > grid_tick(t0, k - 1, TICK_HZ);
                if t > reach || !later {
                    break;
                }
                self.apply_until(&chunk, &mut at, t);
                self.push_tick(t)?;
            }
        }
        self.apply_until(&chunk, &mut at, i64::MAX);
        Ok(())
    }

    /// Tells `frames_to` the kept frames settled since it was last told. Once the origin is
    /// known, the frame at it is final (later samples lie after it), and so is each kept
    /// frame after it, but for the end: the recording may end before some of those told.
    fn tell_frames(&mut self, closed: bool) {
        let (Some(to), Some(_)) = (&self.frames_to, self.t0) else {
            return;
        };
        if !self.told.0 {
            if let Some((_, ordinal)) = self.frames.at_origin {
                let _ = to.send(ordinal);
            }
            self.told.0 = true;
        }
        for &(_, ordinal, kept) in &self.frames.after[self.told.1..] {
            if kept {
                let _ = to.send(ordinal);
            }
        }
        self.told.1 = self.frames.after.len();
        if closed {
            self.frames_to = None;
        }
    }

    /// Applies the chunk's samples at or before `t`, from the positions `at` (one a stream).
    fn apply_until(&mut self, chunk: &Chunk, at: &mut [usize; 5], t: i64) {
        let t0 = self.t0;
        while let Some(s) = chunk.js.get(at[0]).filter(|s| s.t <= t) {
            self.js.apply(s);
            at[0] += 1;
        }
        while let Some(s) = chunk.cmd.get(at[1]).filter(|s| s.t <= t) {
            self.cmd.apply(s);
            at[1] += 1;
        }
        while let Some(s) = chunk.orient.get(at[2]).filter(|s| s.t <= t) {
            self.orient = Some(s.value);
            self.orient_span = extend(self.orient_span, s.t);
            self.orient_count += 1;
            self.orient_duplicates.see(s.t);
            at[2] += 1;
        }
        while let Some(s) = chunk.images.get(at[3]).filter(|s| s.t <= t) {
            self.frames.take(s, t0);
            at[3] += 1;
        }
        while let Some(s) = chunk.game.get(at[4]).filter(|s| s.t <= t) {
            self.game = Some(s.value);
            self.game_count += 1;
            at[4] += 1;
        }
    }

    /// The tick at `t` from every stream's last value (all have started: `t` >= origin).
    fn push_tick(&mut self, t: i64) -> Result<(), StoreError> {
        let o = self
            .orient
            .expect("the origin is after the first orientation");
        self.ticks.push(&Tick {
            time_ns: t,
            joint_state: self.js.values,
            joint_command: self.cmd.values,
            orientation: o.q,
            roll: o.roll,
            pitch: o.pitch,
            game_state: self.game.unwrap_or(GameState::Unknown),
        })
    }

    /// Why the segment has no origin: the first synchronized modality missing.
    fn missing(&self) -> String {
        if self.js.span.is_none() {
            return "no joint state".into();
        }
        if let Err(j) = self.cmd.all_started() {
            return format!("no command for joint {}", CANONICAL_JOINTS[j]);
        }
        "no orientation".into()
    }

    /// The recording, and its ticks cut at the segment's end.
    fn finish(
        mut self,
        c: &Streams,
        name: String,
        segment: usize,
        segments: usize,
    ) -> Result<(Recording, TickSpool), ImportError> {
        let fail = |reason: String| ImportError::NoSync {
            recording: name.clone(),
            reason,
        };
        let Some(t0) = self.t0 else {
            return Err(fail(self.missing()));
        };
        let end = Spans::after(&self, &Chunk::default())
            .end()
            .unwrap_or(i64::MIN);
        let n = ticks_until(t0, self.ticks.len(), end);
        if n == 0 {
            return Err(fail("the synchronized streams do not overlap".into()));
        }
        self.ticks.truncate(n);
        let last_tick = grid_tick(t0, n as u64 - 1, TICK_HZ);
        let (frames, thinned) = self.frames.kept(last_tick);
        let mut warnings = c.warnings.clone();
        warnings.extend(self.late_joint_warnings(t0));
        let mut anomalies = c
            .timeline
            .as_ref()
            .map(|t| t.anomalies.clone())
            .unwrap_or_default();
        anomalies.duplicate_times = self.js.duplicates.count
            + self.cmd.duplicates.count
            + self.orient_duplicates.count
            + self.frames.duplicates.count;
        let stored = n as u64;
        let report = ImportReport {
            input: Counts {
                joint_states: self.js.count,
                joint_commands: self.cmd.count,
                orientation: self.orient_count,
                images: self.frames.count,
                game_state: self.game_count,
            },
            stored: Counts {
                joint_states: stored,
                joint_commands: stored,
                orientation: stored,
                images: frames.len() as u64,
                game_state: stored,
            },
            frames_thinned: thinned,
            dropped: c.dropped.clone(),
            anomalies,
            imu_source: c.imu_source.clone(),
            duration_s: (last_tick - t0) as f64 / 1e9,
            segment,
            segments,
            warnings,
        };
        let mut rec = Recording {
            frame_times_ns: frames.iter().map(|f| f.0).collect(),
            frame_ordinals: frames.iter().map(|f| f.1).collect(),
            ..Recording::default()
        };
        rec.meta.name = name;
        rec.meta.t0_ns = t0;
        rec.meta.topics = c.topics.clone();
        rec.meta.camera_size = c.camera_size;
        rec.meta.report = report;
        Ok((rec, self.ticks))
    }

    /// A warning per joint with no state at the origin (held at 0 until its first).
    fn late_joint_warnings(&self, t0: i64) -> Vec<String> {
        (0..JOINT_COUNT)
            .filter(|&j| self.js.first[j].is_none_or(|t| t > t0))
            .map(|j| {
                format!(
                    "joint {} has no state at the origin (0 until its first)",
                    CANONICAL_JOINTS[j]
                )
            })
            .collect()
    }
}

/// How many of the first `len` ticks of the grid from `t0` lie at or before `end`.
fn ticks_until(t0: i64, len: usize, end: i64) -> usize {
    let (mut lo, mut hi) = (0, len);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if grid_tick(t0, mid as u64, TICK_HZ) <= end {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    lo
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::resample::{Admit, Timeline};
    use crate::rng::SplitMix;

    /// Pushes one random message onto `to` as pass one would: timed with jitter (some of it
    /// past the reorder window, dropped), joint states naming subsets, a camera fast
    /// enough to be thinned.
    fn message(
        rng: &mut SplitMix,
        tl: &mut Timeline,
        t: i64,
        ordinal: u64,
        to: &mut [&mut Streams],
    ) {
        let at = if rng.next_u64().is_multiple_of(5) {
            t - (rng.next_u64() % 80_000_000) as i64
        } else {
            t
        };
        let stream = rng.next_u64() % 9;
        let Admit::Keep(segment) = tl.admit(at, stream < 6) else {
            return;
        };
        let mut joints = |all: bool| {
            let mask = (1u32 << JOINT_COUNT) - 1;
            let present = if all {
                mask
            } else {
                rng.next_u64() as u32 & mask
            };
            let mut values = [0.0; JOINT_COUNT];
            values.iter_mut().for_each(|v| *v = rng.uniform(-1.0, 1.0));
            JointSet { values, present }
        };
        fn s<T>(t: i64, segment: usize, value: T) -> Sample<T> {
            Sample { t, segment, value }
        }
        match stream {
            0 | 1 => {
                let v = s(at, segment, joints(stream == 0));
                to.iter_mut().for_each(|c| c.joint_states.push(v));
            }
            2 | 3 => {
                let v = s(at, segment, joints(true));
                to.iter_mut().for_each(|c| c.joint_commands.push(v));
            }
            4 | 5 => {
                let o = Orientation {
                    q: [rng.uniform(-1.0, 1.0), 0.0, 0.0, 1.0],
                    roll: rng.uniform(-1.0, 1.0),
                    pitch: rng.uniform(-1.0, 1.0),
                };
                to.iter_mut()
                    .for_each(|c| c.orientation.push(s(at, segment, o)));
            }
            6 | 7 => to
                .iter_mut()
                .for_each(|c| c.images.push(s(at, segment, ordinal))),
            _ => to
                .iter_mut()
                .for_each(|c| c.game_state.push(s(at, segment, GameState::Playing))),
        }
    }

    /// The last joint value at or before `tick` by brute force (ties: the later in file
    /// order), among one segment's samples.
    fn last_at(samples: &[Sample<JointSet>], segment: usize, j: usize, tick: i64) -> Option<f64> {
        let mut best: Option<(i64, f64)> = None;
        for s in samples.iter().filter(|s| s.segment == segment) {
            if s.value.present & (1 << j) != 0 && s.t <= tick && best.is_none_or(|b| s.t >= b.0) {
                best = Some((s.t, s.value.values[j]));
            }
        }
        best.map(|b| b.1)
    }

    /// The recording with its ticks in memory.
    fn whole(r: Result<(Recording, TickSpool), ImportError>) -> Recording {
        let (mut rec, ticks) = r.expect("a recording");
        rec.ticks = ticks.into_ticks().expect("ticks read back");
        rec
    }

    /// Handed over at random points as the timeline seals them (the ticks spooled to a file
    /// a few at a time), or all at the end (in memory): the same recordings; and each tick
    /// the last value at or before it, by brute force.
    #[test]
    fn streaming_equals_all_at_once_and_brute_force() {
        let dir = std::env::temp_dir().join(format!("soccerdata-build-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("a spool directory");
        for seed in 0..8 {
            let mut rng = SplitMix(seed);
            let mut tl = Timeline::new(50_000_000, 1_000_000_000);
            let (mut pending, mut all) = (Streams::default(), Streams::default());
            let (told, kept) = std::sync::mpsc::channel();
            let mut streamed = Resampler::new(Some(dir.clone()), 16, Some(told));
            let mut t = 1_000_000_000i64;
            for i in 0..6_000u64 {
                t += 1_000_000 + (rng.next_u64() % 2_000_000) as i64;
                if i == 4_000 {
                    t -= 30_000_000_000;
                }
                message(&mut rng, &mut tl, t, i, &mut [&mut pending, &mut all]);
                if rng.next_u64().is_multiple_of(50) {
                    let (current, bound) = tl.sealed();
                    let sealed = Sealed::take_from(&mut pending, current, Some(bound));
                    streamed.take(sealed).expect("spooled");
                }
            }
            let last = tl.segments() - 1;
            let rest = Sealed::take_from(&mut pending, last, None);
            streamed.take(rest).expect("spooled");
            let mut at_once = Resampler::new(None, TickSpool::BLOCK, None);
            let samples = (all.joint_states.clone(), all.joint_commands.clone());
            let all = Sealed::take_from(&mut all, last, None);
            at_once.take(all).expect("in memory");
            let c = Streams {
                timeline: Some(tl),
                ..Streams::default()
            };
            let a = streamed.recordings(&c, "r");
            // The first segment's kept frames, as told while streaming, begin with its frames.
            let told: Vec<u64> = kept.try_iter().collect();
            let first = a[0].as_ref().map(|(r, _)| r.frame_ordinals.clone());
            let first = first.expect("the first segment");
            assert!(
                told.len() >= first.len() && told[..first.len()] == first[..],
                "seed {seed}"
            );
            let b = at_once.recordings(&c, "r");
            assert_eq!(a.len(), 2, "seed {seed}: a clock jump, two segments");
            for (segment, (a, b)) in a.into_iter().zip(b).enumerate() {
                let spooled = a.as_ref().is_ok_and(|(_, t)| t.is_on_disk());
                assert!(spooled, "seed {seed}: ticks in the file");
                let (a, b) = (whole(a), whole(b));
                assert_eq!(a, b, "seed {seed} segment {segment}");
                assert!(a.ticks.len() > 50 && !a.frame_times_ns.is_empty());
                for (k, &tick) in a.ticks.time_ns.iter().enumerate() {
                    for j in 0..JOINT_COUNT {
                        let state = last_at(&samples.0, segment, j, tick).unwrap_or(0.0);
                        assert_eq!(a.ticks.joint_state[k][j], state, "seed {seed} tick {k}");
                        let command = last_at(&samples.1, segment, j, tick);
                        assert_eq!(Some(a.ticks.joint_command[k][j]), command);
                    }
                }
                let seg_js = samples.0.iter().filter(|s| s.segment == segment);
                let end = seg_js.map(|s| s.t).max().expect("states");
                assert!(*a.ticks.time_ns.last().expect("ticks") <= end);
            }
        }
        let _ = std::fs::remove_dir(&dir);
    }
}
