//! `drive`'s engine on threads of its own: predictions on one; camera frames through the
//! backbone on another, at a lower scheduling priority, so that encoding a frame (longer
//! than a 50 Hz tick at 224 px) never holds a prediction back. What the node hands them
//! is bounded and the newest wins: an engine slower than real time drops stale work (and
//! counts it) rather than building a backlog.

use std::collections::VecDeque;
use std::sync::{mpsc, Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Instant;

use super::Ros2Error;
use crate::frame::Rgb;
use crate::joints::JOINT_COUNT;
use crate::model::{Engine, FrameStage, Sample, TickInput, Trajectory};
use crate::recording::TICK_HZ;

/// What makes predictions (the engine; a stand-in in the tests).
pub(super) trait Predictor {
    fn push_tick(&mut self, tick: TickInput);
    fn push_features(&mut self, features: Vec<f32>);
    /// `[F * 20]` radians from the tick after the newest.
    fn predict(&mut self) -> Vec<f32>;
}

/// What turns a frame into features, or drops it (thinning).
pub(super) trait Encoder: Send + 'static {
    fn offer(&mut self, frame: &Rgb, time_ns: i64) -> Option<Vec<f32>>;
}

impl Predictor for Engine {
    fn push_tick(&mut self, tick: TickInput) {
        Engine::push_tick(self, tick)
    }
    fn push_features(&mut self, features: Vec<f32>) {
        Engine::push_features(self, features)
    }
    fn predict(&mut self) -> Vec<f32> {
        self.infer()
    }
}

impl Encoder for FrameStage {
    fn offer(&mut self, frame: &Rgb, time_ns: i64) -> Option<Vec<f32>> {
        FrameStage::offer(self, frame, time_ns)
    }
}

/// How much waiting work is worth keeping: what one window can see.
#[derive(Debug, Clone, Copy)]
pub(super) struct Limits {
    pub ticks: usize,
    pub frames: usize,
}

/// Work dropped because a newer one came before it was taken.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Dropped {
    pub ticks: usize,
    pub frames: usize,
}

/// Work handed over and not yet taken.
#[derive(Default)]
struct Inbox {
    ticks: VecDeque<TickInput>,
    /// The newest tick's instant and the robot's command at it (the prediction's hold).
    newest: Option<(i64, [f64; JOINT_COUNT])>,
    /// A prediction from the newest tick, asked for at this instant.
    asked: Option<Instant>,
    /// Frames for the encoder, oldest first.
    frames: VecDeque<(Rgb, i64)>,
    /// Encoded frames for the engine, oldest first.
    features: VecDeque<Vec<f32>>,
    closed: bool,
    dropped: Dropped,
}

/// Appends `item`, dropping the oldest beyond `limit`; returns how many were dropped.
fn push_bounded<T>(queue: &mut VecDeque<T>, item: T, limit: usize) -> usize {
    queue.push_back(item);
    let over = queue.len().saturating_sub(limit.max(1));
    queue.drain(..over);
    over
}

impl Inbox {
    fn tick(&mut self, limits: Limits, at_ns: i64, hold: [f64; JOINT_COUNT], tick: TickInput) {
        self.dropped.ticks += push_bounded(&mut self.ticks, tick, limits.ticks);
        self.newest = Some((at_ns, hold));
    }

    fn frame(&mut self, limits: Limits, frame: Rgb, time_ns: i64) {
        self.dropped.frames += push_bounded(&mut self.frames, (frame, time_ns), limits.frames);
    }

    fn features(&mut self, limits: Limits, features: Vec<f32>) {
        self.dropped.frames += push_bounded(&mut self.features, features, limits.frames);
    }

    /// Anything for the engine's thread.
    fn for_engine(&self) -> bool {
        self.closed || self.asked.is_some() || !self.ticks.is_empty() || !self.features.is_empty()
    }
}

/// The inbox and the bell both threads wait on.
struct Shared {
    inbox: Mutex<Inbox>,
    bell: Condvar,
    limits: Limits,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Inbox> {
        // A thread that panicked holding the lock left the inbox whole (every change to
        // it is one push or take).
        self.inbox.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn wait_until(&self, ready: impl Fn(&Inbox) -> bool) -> MutexGuard<'_, Inbox> {
        let mut inbox = self.lock();
        while !ready(&inbox) {
            inbox = self.bell.wait(inbox).unwrap_or_else(|e| e.into_inner());
        }
        inbox
    }

    fn change(&self, f: impl FnOnce(&mut Inbox, Limits)) {
        f(&mut self.lock(), self.limits);
        self.bell.notify_all();
    }
}

/// A finished prediction.
pub(super) struct Done {
    pub trajectory: Trajectory,
    /// The robot's command at the newest tick the prediction saw.
    pub hold: [f64; JOINT_COUNT],
    /// Its computation.
    pub ms: f64,
    /// From being asked for to its start.
    pub waited_ms: f64,
}

/// What the threads did, at the end.
pub(super) struct Finished {
    pub frames_encoded: usize,
    /// Each kept frame's encoding (ms).
    pub encodes: Sample,
    pub dropped: Dropped,
}

/// The engine's threads, running.
pub(super) struct Worker {
    shared: Arc<Shared>,
    done: mpsc::Receiver<Done>,
    thread: JoinHandle<Result<Finished, String>>,
}

impl Worker {
    /// `make` builds the predictor and the encoder on the engine's thread (a model's
    /// weights are packed there while the caller goes on).
    pub fn start<P, E>(
        limits: Limits,
        make: impl FnOnce() -> (P, Option<E>) + Send + 'static,
    ) -> Result<Worker, Ros2Error>
    where
        P: Predictor + 'static,
        E: Encoder,
    {
        let shared = Arc::new(Shared {
            inbox: Mutex::new(Inbox::default()),
            bell: Condvar::new(),
            limits,
        });
        let (tx, done) = mpsc::channel();
        let s = shared.clone();
        let thread = std::thread::Builder::new()
            .name("soccerdata-engine".into())
            .spawn(move || {
                let (predictor, encoder) = make();
                predictions(predictor, encoder, &s, &tx)
            })
            .map_err(|e| Ros2Error::Engine(e.to_string()))?;
        Ok(Worker {
            shared,
            done,
            thread,
        })
    }

    fn running(&self) -> Result<(), Ros2Error> {
        match self.thread.is_finished() {
            true => Err(Ros2Error::Engine("stopped".into())),
            false => Ok(()),
        }
    }

    /// The tick at `at_ns`, with the robot's command at it.
    pub fn tick(
        &self,
        at_ns: i64,
        hold: [f64; JOINT_COUNT],
        tick: TickInput,
    ) -> Result<(), Ros2Error> {
        self.running()?;
        self.shared.change(|i, l| i.tick(l, at_ns, hold, tick));
        Ok(())
    }

    /// A camera frame taken at `time_ns`, for the encoder.
    pub fn frame(&self, frame: Rgb, time_ns: i64) {
        self.shared.change(|i, l| i.frame(l, frame, time_ns));
    }

    /// A prediction from the newest tick.
    pub fn ask(&self) -> Result<(), Ros2Error> {
        self.running()?;
        self.shared.change(|i, _| i.asked = Some(Instant::now()));
        Ok(())
    }

    /// The predictions finished since the last call.
    pub fn finished(&self) -> impl Iterator<Item = Done> + '_ {
        self.done.try_iter()
    }

    /// Ends the threads (work not taken is left) and says what they did.
    pub fn finish(self) -> Result<Finished, Ros2Error> {
        self.shared.change(|i, _| i.closed = true);
        self.thread
            .join()
            .map_err(|_| Ros2Error::Engine("the engine panicked".into()))?
            .map_err(Ros2Error::Engine)
    }
}

/// The engine's thread: ticks and features as they come, a prediction when asked; the
/// encoder's thread beside it while it runs.
fn predictions<P: Predictor, E: Encoder>(
    mut predictor: P,
    encoder: Option<E>,
    shared: &Arc<Shared>,
    done: &mpsc::Sender<Done>,
) -> Result<Finished, String> {
    let encoding = match encoder {
        Some(e) => {
            let s = shared.clone();
            let t = std::thread::Builder::new()
                .name("soccerdata-frames".into())
                .spawn(move || frames(e, &s))
                .map_err(|e| e.to_string())?;
            Some(t)
        }
        None => None,
    };
    let dt = (1e9 / TICK_HZ) as i64;
    loop {
        let mut inbox = shared.wait_until(Inbox::for_engine);
        if inbox.closed {
            break;
        }
        let ticks = std::mem::take(&mut inbox.ticks);
        let features = std::mem::take(&mut inbox.features);
        let asked = inbox.asked.take();
        let newest = inbox.newest;
        drop(inbox);
        ticks.into_iter().for_each(|t| predictor.push_tick(t));
        features
            .into_iter()
            .for_each(|f| predictor.push_features(f));
        if let (Some(asked), Some((at, hold))) = (asked, newest) {
            let began = Instant::now();
            let flat = predictor.predict();
            let d = Done {
                trajectory: Trajectory::from_flat(at + dt, dt, &flat),
                hold,
                ms: began.elapsed().as_secs_f64() * 1e3,
                waited_ms: (began - asked).as_secs_f64() * 1e3,
            };
            if done.send(d).is_err() {
                break;
            }
        }
    }
    shared.change(|i, _| i.closed = true);
    let (frames_encoded, encodes) = match encoding {
        Some(t) => t
            .join()
            .map_err(|_| "the frame encoder panicked".to_string())??,
        None => (0, Sample::default()),
    };
    let dropped = shared.lock().dropped;
    Ok(Finished {
        frames_encoded,
        encodes,
        dropped,
    })
}

/// The encoder's thread: the oldest waiting frame at a time, on a pool of its own whose
/// threads yield the cores to the predictions.
fn frames<E: Encoder>(mut encoder: E, shared: &Shared) -> Result<(usize, Sample), String> {
    lower_priority();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(rayon::current_num_threads())
        .thread_name(|i| format!("soccerdata-frames-{i}"))
        .start_handler(|_| lower_priority())
        .build()
        .map_err(|e| e.to_string())?;
    let (mut kept, mut encodes) = (0, Sample::default());
    loop {
        let mut inbox = shared.wait_until(|i| i.closed || !i.frames.is_empty());
        let Some((frame, at)) = inbox.frames.pop_front().filter(|_| !inbox.closed) else {
            break;
        };
        drop(inbox);
        let began = Instant::now();
        if let Some(f) = pool.install(|| encoder.offer(&frame, at)) {
            kept += 1;
            encodes.push(began.elapsed().as_secs_f64() * 1e3);
            shared.change(|i, l| i.features(l, f));
        }
    }
    Ok((kept, encodes))
}

/// The calling thread's scheduling priority lowered (Linux: nice 10, which any thread may
/// do to itself): beside a thread at the default it gets about a tenth of a busy core.
fn lower_priority() {
    #[cfg(target_os = "linux")]
    // SAFETY: plain system calls on this thread's own id.
    unsafe {
        libc::setpriority(libc::PRIO_PROCESS, libc::gettid() as libc::id_t, 10);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::GameState;
    use std::time::Duration;

    fn tick(v: f32) -> TickInput {
        TickInput {
            joint_state: [v; JOINT_COUNT],
            command: [v; JOINT_COUNT],
            orientation: [0.0, 0.0, 0.0, 1.0],
            roll: 0.0,
            pitch: 0.0,
            game_state: GameState::Playing,
        }
    }

    fn frame() -> Rgb {
        Rgb {
            width: 1,
            height: 1,
            data: vec![0; 3],
        }
    }

    const LIMITS: Limits = Limits {
        ticks: 8,
        frames: 3,
    };

    /// A backlog the engine did not take keeps only what one window can see, the newest,
    /// and counts the rest.
    #[test]
    fn the_inbox_keeps_the_newest_work_and_counts_the_rest() {
        let mut inbox = Inbox::default();
        for k in 0..1000 {
            inbox.tick(LIMITS, k, [k as f64; JOINT_COUNT], tick(k as f32));
        }
        for k in 0..50 {
            inbox.frame(LIMITS, frame(), k);
            inbox.features(LIMITS, vec![k as f32]);
        }
        assert_eq!(inbox.ticks.len(), 8);
        assert_eq!(inbox.ticks[0].command[0], 992.0);
        assert_eq!(inbox.newest.map(|n| n.0), Some(999));
        assert_eq!(
            inbox.frames.iter().map(|f| f.1).collect::<Vec<_>>(),
            [47, 48, 49]
        );
        assert_eq!(inbox.features.back(), Some(&vec![49.0]));
        assert_eq!(
            inbox.dropped,
            Dropped {
                ticks: 992,
                frames: 94
            }
        );
    }

    /// Counts what it was handed; each prediction says how many ticks and features it saw,
    /// after waiting for the gate (when it has one).
    struct Counting {
        ticks: usize,
        features: usize,
        gate: Option<mpsc::Receiver<()>>,
    }

    impl Counting {
        fn new(gate: Option<mpsc::Receiver<()>>) -> Counting {
            Counting {
                ticks: 0,
                features: 0,
                gate,
            }
        }
    }

    impl Predictor for Counting {
        fn push_tick(&mut self, _: TickInput) {
            self.ticks += 1;
        }
        fn push_features(&mut self, _: Vec<f32>) {
            self.features += 1;
        }
        fn predict(&mut self) -> Vec<f32> {
            if let Some(g) = &self.gate {
                let _ = g.recv();
            }
            let mut out = vec![0.0; JOINT_COUNT];
            out[0] = self.ticks as f32;
            out[1] = self.features as f32;
            out
        }
    }

    /// Encodes only when its gate opens.
    struct Gated(mpsc::Receiver<()>);

    impl Encoder for Gated {
        fn offer(&mut self, _: &Rgb, _: i64) -> Option<Vec<f32>> {
            self.0.recv().ok().map(|_| vec![1.0])
        }
    }

    /// Long enough that only a deadlock (the bug) reaches it.
    const STUCK: Duration = Duration::from_secs(60);

    fn next(w: &Worker) -> Done {
        w.done.recv_timeout(STUCK).expect("no prediction came")
    }

    /// A prediction asked for while a frame is being encoded is made then, not after the
    /// frame: the encoder here never finishes until the test lets it.
    #[test]
    fn a_prediction_does_not_wait_for_a_frame_being_encoded() {
        let (open, gate) = mpsc::channel();
        let w = Worker::start(LIMITS, move || (Counting::new(None), Some(Gated(gate)))).unwrap();
        w.frame(frame(), 0);
        w.tick(0, [0.5; JOINT_COUNT], tick(0.5)).unwrap();
        w.ask().unwrap();
        let d = next(&w);
        assert_eq!(d.hold, [0.5; JOINT_COUNT]);
        assert_eq!(d.trajectory.start_ns, 20_000_000);
        // Made with the tick and without the frame still in the encoder.
        let first = d.trajectory.points[0];
        assert_eq!((first[0], first[1]), (1.0, 0.0));
        // Once encoded, the frame's features reach the engine.
        open.send(()).unwrap();
        let seen = (0..)
            .map(|k| {
                w.tick(k, [0.0; JOINT_COUNT], tick(0.0)).unwrap();
                w.ask().unwrap();
                next(&w).trajectory.points[0][1]
            })
            .find(|&features| features == 1.0);
        assert_eq!(seen, Some(1.0));
        let f = w.finish().unwrap();
        assert_eq!(f.frames_encoded, 1);
        assert_eq!(f.encodes.seen(), 1);
    }

    /// Work handed to an engine busy with a slow prediction waits bounded: when it is free
    /// again it takes only the newest of it.
    #[test]
    fn a_slow_prediction_leaves_only_the_newest_ticks_waiting() {
        let (open, gate) = mpsc::channel();
        let w = Worker::start(LIMITS, move || (Counting::new(Some(gate)), None::<Gated>)).unwrap();
        w.tick(0, [0.0; JOINT_COUNT], tick(0.0)).unwrap();
        w.ask().unwrap();
        // The engine takes the tick and the request, then waits in its prediction (the
        // inbox is empty once it has taken them).
        while w.shared.lock().asked.is_some() {
            std::thread::yield_now();
        }
        for k in 1..=500 {
            w.tick(k, [0.0; JOINT_COUNT], tick(0.0)).unwrap();
        }
        assert_eq!(w.shared.lock().ticks.len(), LIMITS.ticks);
        open.send(()).unwrap();
        assert_eq!(next(&w).trajectory.points[0][0], 1.0);
        w.ask().unwrap();
        open.send(()).unwrap();
        let d = next(&w);
        assert_eq!(d.trajectory.points[0][0], 1.0 + LIMITS.ticks as f32);
        assert_eq!(d.trajectory.start_ns, 500 + 20_000_000);
        let f = w.finish().unwrap();
        assert_eq!(f.dropped.ticks, 500 - LIMITS.ticks);
    }
}
