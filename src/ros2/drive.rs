//! `drive`: the policy as a live ROS 2 node. It finds the profile's topics among those
//! published in the domain (the first of each list on offer, as import picks them in a
//! bag), reads them through import's own projections ([`LiveInputs`]), and at every 50 Hz
//! tick hands the engine the resampled tick; the engine runs on a thread of its own, one
//! prediction whenever it is idle, and the delay-compensating player executes the newest
//! trajectory at the point whose time is now, published as the robot's command message.
//!
//! What it does around that, as a robot needs: nothing is published until every modality
//! has a sample (and it says which ones it is waiting for); a joint state older than the
//! stale limit holds the last published command (counted, never extrapolated); a status
//! line each second (and `/diagnostics`); `stop` ends it cleanly.

use std::borrow::Cow;
use std::cell::Cell;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use super::dds::{Cdr, Delivery, Domain, Reader, Writer};
use super::engine_worker::{Limits, Worker};
use super::play::CLOCK_TYPE;
use super::Ros2Error;
use crate::bag::{values, DecodePlan, Message, MsgLibrary, Topic, Value};
use crate::frame::{resize, Rgb};
use crate::import::{ImportError, ImportOptions, ImportProfile, LiveInputs, TimeSource, Waiting};
use crate::joints::{CANONICAL_JOINTS, JOINT_COUNT};
use crate::model::{
    quantile, write_commands, Clock, Engine, EngineTiming, ExecutionScore, ModelConfig, Player,
    Sample, TickInput, Trained,
};
use crate::recording::TICK_HZ;

use super::drive_report::{DriveEvent, DriveReport, Status};

#[derive(Debug, Clone)]
pub struct DriveOptions {
    pub domain_id: u16,
    /// DDIM steps for a teacher (a distilled model always uses one).
    pub steps: Option<usize>,
    pub seed: u64,
    /// Commands published per second.
    pub rate_hz: f64,
    /// No joint state for longer than this (ms) makes the inputs stale.
    pub stale_ms: f64,
    /// Where the commands go (default: the profile's joint-command topic in use).
    pub command_topic: Option<String>,
    /// Their type (default: the type the robot's commands are published as).
    pub command_type: Option<String>,
    /// Stop after publishing for this many seconds.
    pub duration: Option<f64>,
    /// Time from `/clock` (a bag played with its clock) instead of the system's.
    pub use_sim_time: bool,
    /// Write every published command (its instant, its positions) to this MCAP, topic
    /// `/drive/command`.
    pub output: Option<PathBuf>,
    pub msg_paths: Vec<PathBuf>,
}

impl Default for DriveOptions {
    fn default() -> Self {
        DriveOptions {
            domain_id: 0,
            steps: None,
            seed: 0,
            rate_hz: TICK_HZ,
            stale_ms: 100.0,
            command_topic: None,
            command_type: None,
            duration: None,
            use_sim_time: false,
            output: None,
            msg_paths: Vec::new(),
        }
    }
}

/// The node's time: the system clock as nanoseconds since the epoch (ROS time), or the
/// newest `/clock` message.
#[derive(Clone)]
struct NodeClock {
    base: Instant,
    base_ns: i64,
    sim: Option<Rc<Cell<Option<i64>>>>,
}

impl NodeClock {
    fn new(sim: bool) -> NodeClock {
        let base_ns = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i64);
        NodeClock {
            base: Instant::now(),
            base_ns,
            sim: sim.then(|| Rc::new(Cell::new(None))),
        }
    }

    /// `None` while simulated time has not started.
    fn now(&self) -> Option<i64> {
        match &self.sim {
            Some(c) => c.get(),
            None => Some(self.base_ns + self.base.elapsed().as_nanos() as i64),
        }
    }
}

impl Clock for NodeClock {
    fn now_ns(&self) -> i64 {
        self.now().unwrap_or(0)
    }
}

/// A topic of `type_name`, with its decoder from the built-in (and `--msg-path`)
/// definitions.
fn topic_of(lib: &MsgLibrary, name: String, type_name: String) -> Topic {
    Topic {
        decoder: DecodePlan::compile(&lib.registry, &type_name)
            .map(Arc::new)
            .map_err(|e| e.to_string()),
        name,
        type_name,
        message_encoding: "cdr".into(),
        count: 1,
        latched: false,
    }
}

/// The topics published in the domain, and whether this node is the robot's only source of
/// commands: when no one publishes any of the profile's joint-command topics, its own
/// commands (on the first of them, as `command_type`) are the command history.
fn offered(
    domain: &Domain,
    lib: &MsgLibrary,
    profile: &ImportProfile,
    command_type: &str,
) -> (Vec<Topic>, bool) {
    let mut topics: Vec<Topic> = domain
        .published()
        .into_iter()
        .map(|p| topic_of(lib, p.topic, p.type_name))
        .collect();
    let candidates = &profile.topics.joint_commands;
    let commanded = topics.iter().any(|t| candidates.contains(&t.name));
    match candidates.first() {
        Some(own) if !commanded => {
            topics.push(topic_of(lib, own.clone(), command_type.to_string()));
            (topics, true)
        }
        _ => (topics, false),
    }
}

/// Waits until the profile's required topics are published; the topics then on offer.
fn discover(
    domain: &Domain,
    lib: &MsgLibrary,
    profile: &ImportProfile,
    options: &ImportOptions,
    command_type: &str,
    stop: &AtomicBool,
    on_event: &mut dyn FnMut(DriveEvent),
) -> Result<(Vec<Topic>, bool), Ros2Error> {
    let label = domain.label();
    let mut last = None;
    let mut found_at: Option<Instant> = None;
    loop {
        if stop.load(Ordering::Relaxed) {
            return Err(Ros2Error::Stopped);
        }
        let (topics, alone) = offered(domain, lib, profile, command_type);
        let inputs = LiveInputs::new(&label, &topics, profile, options);
        // A model that sees images needs a camera as much as joint states.
        let inputs = match inputs {
            Ok(i) if options.images && !i.topics().contains_key("images") => {
                Err(ImportError::MissingTopic {
                    path: label.clone(),
                    what: "camera images".into(),
                    candidates: profile.topics.images.clone(),
                })
            }
            other => other,
        };
        match inputs {
            // Once the required ones are there, a moment more for the optional ones
            // (an IMU announced just after tf).
            Ok(_) => match found_at {
                Some(t) if t.elapsed() >= Duration::from_millis(500) => return Ok((topics, alone)),
                Some(_) => {}
                None => found_at = Some(Instant::now()),
            },
            Err(ImportError::MissingTopic {
                what, candidates, ..
            }) => {
                let w = vec![format!(
                    "a publisher of {what} ({})",
                    candidates.join(" or ")
                )];
                if last.as_ref() != Some(&w) {
                    on_event(DriveEvent::Waiting(w.clone()));
                    last = Some(w);
                }
            }
            Err(e) => return Err(e.into()),
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The recorded name of each canonical joint under `profile` (the canonical name when the
/// profile maps none to it).
fn recorded_names(profile: &ImportProfile) -> Value<'static> {
    Value::Array(
        CANONICAL_JOINTS
            .iter()
            .map(|c| {
                let name = profile
                    .joints
                    .iter()
                    .find(|(_, canonical)| canonical == c)
                    .map_or(c.to_string(), |(recorded, _)| recorded.clone());
                Value::String(Cow::Owned(name))
            })
            .collect(),
    )
}

/// A topic's writer with its message plan.
struct Out {
    writer: Writer,
    plan: DecodePlan,
}

impl Out {
    fn new(
        domain: &Domain,
        lib: &MsgLibrary,
        topic: &str,
        type_name: &str,
    ) -> Result<Out, Ros2Error> {
        Ok(Out {
            writer: domain.writer(topic, type_name, Delivery::Reliable { depth: 10 })?,
            plan: DecodePlan::compile(&lib.registry, type_name)?,
        })
    }

    fn encode(&self, v: &Value<'_>) -> Result<Vec<u8>, Ros2Error> {
        self.plan.encode(v).map_err(|source| Ros2Error::Encode {
            topic: self.writer.topic.clone(),
            source,
        })
    }

    fn send(&self, v: &Value<'_>) -> Result<(), Ros2Error> {
        Ok(self.writer.write(Cdr(self.encode(v)?))?)
    }
}

/// `diagnostic_msgs/DiagnosticArray` with one status: the period's figures.
fn diagnostics(stamp_ns: u64, s: &Status, warn: bool) -> Value<'static> {
    let kv = |k: &'static str, v: String| {
        Value::Struct(vec![
            ("key", Value::String(Cow::Borrowed(k))),
            ("value", Value::String(Cow::Owned(v))),
        ])
    };
    let status = Value::Struct(vec![
        ("level", Value::UInt(warn as u64)),
        ("name", Value::String(Cow::Borrowed("soccerdata drive"))),
        ("message", Value::String(Cow::Owned(s.to_string()))),
        ("hardware_id", Value::String(Cow::Borrowed(""))),
        (
            "values",
            Value::Array(vec![
                kv("rate_hz", format!("{:.2}", s.rate_hz)),
                kv("latency_ms_p50", format!("{:.3}", s.latency_ms_p50)),
                kv("latency_ms_p99", format!("{:.3}", s.latency_ms_p99)),
                kv("dropped_points", s.dropped_points.to_string()),
                kv("stale_ticks", s.stale_ticks.to_string()),
                kv("stale_input_ticks", s.stale_input_ticks.to_string()),
                kv("write_errors", s.write_errors.to_string()),
            ]),
        ),
    ]);
    Value::Struct(vec![
        ("header", values::header(stamp_ns, "")),
        ("status", Value::Array(vec![status])),
    ])
}

/// Runs the node for the model in `model_dir` until `stop` is set or the duration is up.
pub fn drive(
    model_dir: &Path,
    profile: &ImportProfile,
    opts: &DriveOptions,
    stop: &AtomicBool,
    on_event: &mut dyn FnMut(DriveEvent),
) -> Result<DriveReport, Ros2Error> {
    if !(opts.rate_hz > 0.0 && opts.rate_hz.is_finite()) {
        return Err(Ros2Error::Usage(format!(
            "--rate {} is not a positive rate",
            opts.rate_hz
        )));
    }
    if !(opts.stale_ms >= 1e3 / TICK_HZ && opts.stale_ms.is_finite()) {
        return Err(Ros2Error::Usage(format!(
            "--stale-ms {} is shorter than a tick ({} ms): every tick would be stale",
            opts.stale_ms,
            1e3 / TICK_HZ
        )));
    }
    let trained = Trained::load(model_dir, &crate::model::cpu())?;
    let m = trained.config.model.clone();
    // The engine is made (its weights packed) while discovery runs.
    let steps_each = trained.steps_for(opts.steps);
    let limits = Limits {
        ticks: m.history,
        frames: m.image_history,
    };
    let (steps, seed) = (opts.steps, opts.seed);
    let worker = Worker::start(limits, move || {
        let mut engine = Engine::new(trained, steps, seed);
        let frames = engine.take_frame_stage();
        (engine, frames)
    })?;

    let joined = Instant::now();
    let domain = Domain::join(opts.domain_id, "soccerdata_drive")?;
    let lib = MsgLibrary::with_paths(&opts.msg_paths);
    // Live messages are timed by their arrival on this node's clock: header stamps of a
    // played bag are the recording's, not now.
    let mut live_profile = profile.clone();
    live_profile.time_source = TimeSource::LogTime;
    let options = ImportOptions {
        images: m.use_images,
        msg_paths: opts.msg_paths.clone(),
        ..ImportOptions::default()
    };
    let alone_type = opts
        .command_type
        .clone()
        .unwrap_or_else(|| "bitbots_msgs/msg/JointCommand".into());
    let (topics, alone) = discover(
        &domain,
        &lib,
        &live_profile,
        &options,
        &alone_type,
        stop,
        on_event,
    )?;
    let label = domain.label();
    let live = LiveInputs::new(&label, &topics, &live_profile, &options)?;
    let chosen = live.topics().clone();

    let history_topic = chosen["joint_commands"].clone();
    let history = topics
        .iter()
        .position(|t| t.name == history_topic)
        .expect("chosen among these");
    let command_topic = opts.command_topic.clone().unwrap_or(history_topic.clone());
    // The type the robot's commands have: what is published on the command topic, else on
    // the history topic.
    let command_type = match &opts.command_type {
        Some(t) => t.clone(),
        None => [&command_topic, &history_topic]
            .iter()
            .find_map(|n| topics.iter().find(|t| &t.name == *n))
            .map_or(alone_type.clone(), |t| t.type_name.clone()),
    };
    // Our own commands are the history when we are the only source, or publish where the
    // robot's commands are read from (DDS may or may not hand them back: taken directly,
    // and those read back skipped).
    let own_history = alone || command_topic == history_topic;
    if own_history && topics[history].type_name != command_type {
        return Err(Ros2Error::Usage(format!(
            "commands go out as {command_type} on {command_topic}, but the command history \
             {history_topic} is {}: they cannot be read back as the history",
            topics[history].type_name
        )));
    }
    let commands = Out::new(&domain, &lib, &command_topic, &command_type)?;
    let diag = Out::new(
        &domain,
        &lib,
        "/diagnostics",
        "diagnostic_msgs/msg/DiagnosticArray",
    )?;
    let names = recorded_names(profile);

    // A reader per chosen topic, by index into `topics`.
    let mut readers: Vec<(usize, Reader)> = Vec::new();
    for name in chosen.values() {
        if readers.iter().any(|(i, _)| topics[*i].name == *name)
            || (alone && *name == history_topic)
        {
            continue;
        }
        let i = topics
            .iter()
            .position(|t| t.name == *name)
            .expect("chosen among these");
        let depth = if chosen.get("images") == Some(name) {
            2
        } else {
            256
        };
        readers.push((
            i,
            domain.reader(name, &topics[i].type_name, Delivery::Sensor { depth })?,
        ));
    }
    let clock = NodeClock::new(opts.use_sim_time);
    let clock_reader = match opts.use_sim_time {
        true => Some((
            DecodePlan::compile(&lib.registry, CLOCK_TYPE)?,
            domain.reader("/clock", CLOCK_TYPE, Delivery::Sensor { depth: 8 })?,
        )),
        false => None,
    };

    let dt = (1e9 / TICK_HZ) as i64;
    let mut node = Node {
        m: &m,
        opts,
        topics: &topics,
        label: &label,
        chosen: &chosen,
        readers,
        clock_reader,
        commands,
        diag,
        names,
        worker,
        dt,
        publish_dt: (1e9 / opts.rate_hz) as i64,
        stale_ns: (opts.stale_ms * 1e6) as i64,
        alone,
        own_history,
        history,
        joined,
        player: Player::new(clock.clone()),
        clock,
        live,
        report: DriveReport {
            topics: chosen.clone(),
            command_topic: command_topic.clone(),
            command_type: command_type.clone(),
            waited_s: 0.0,
            ticks: 0,
            published: 0,
            timing: EngineTiming::default(),
            // Accumulated as the commands go out, finished at the end.
            score: ExecutionScore::new(m.target),
            stale_input_ticks: 0,
            late_ticks: 0,
            wait_ms_p50: 0.0,
            wait_ms_p99: 0.0,
            dropped_ticks: 0,
            dropped_frames: 0,
            write_errors: 0,
            bad_messages: 0,
        },
        latencies: Sample::default(),
        waits: Sample::default(),
        period: Period::default(),
        frames: Vec::new(),
        received: 0,
        frames_seen: 0,
        busy: false,
        started_at: None,
        next_tick: None,
        next_publish: i64::MIN,
        next_status: Instant::now() + Duration::from_secs(1),
        last_waiting: None,
        current_hold: None,
        commanded: None,
        last_published: None,
        warned: Default::default(),
        out_times: Vec::new(),
        out_commands: Vec::new(),
    };
    let outcome = node.run(stop, on_event);
    let Node {
        worker,
        report: mut r,
        mut latencies,
        mut waits,
        player,
        out_times,
        out_commands,
        ..
    } = node;
    let mut finished = worker.finish()?;
    outcome?;
    if let Some(out) = &opts.output {
        write_commands(out, "/drive/command", &out_times, &out_commands)?;
    }
    r.timing = EngineTiming::sampled(
        steps_each,
        &mut latencies,
        &mut finished.encodes,
        finished.frames_encoded,
    );
    (r.wait_ms_p50, r.wait_ms_p99) = (waits.quantile(0.5), waits.quantile(0.99));
    (r.dropped_ticks, r.dropped_frames) = (finished.dropped.ticks, finished.dropped.frames);
    r.score = r.score.finish(player.dropped);
    Ok(r)
}

/// The running node: what it reads and writes, and its state from one turn of the loop to
/// the next.
struct Node<'a> {
    m: &'a ModelConfig,
    opts: &'a DriveOptions,
    /// The topics on offer (`readers` and `history` index them).
    topics: &'a [Topic],
    label: &'a Path,
    /// The topic chosen for each role.
    chosen: &'a BTreeMap<String, String>,
    readers: Vec<(usize, Reader)>,
    clock_reader: Option<(DecodePlan, Reader)>,
    commands: Out,
    diag: Out,
    /// The profile's recorded joint names, for the published commands.
    names: Value<'static>,
    /// The engine's threads.
    worker: Worker,
    /// The tick and the publishing periods, and the stale limit (ns).
    dt: i64,
    publish_dt: i64,
    stale_ns: i64,
    /// Nobody else commands the robot.
    alone: bool,
    /// Our own commands are the command history (taken directly, not read back).
    own_history: bool,
    /// The command history's topic.
    history: usize,
    joined: Instant,
    clock: NodeClock,
    player: Player<NodeClock>,
    live: LiveInputs<'a>,
    report: DriveReport,
    latencies: Sample,
    /// From a prediction asked for to its start.
    waits: Sample,
    period: Period,
    /// Frames received, not yet handed to the engine.
    frames: Vec<(i64, Rgb)>,
    received: u64,
    frames_seen: usize,
    /// A prediction is being made.
    busy: bool,
    /// The first tick with every input.
    started_at: Option<i64>,
    next_tick: Option<i64>,
    next_publish: i64,
    next_status: Instant,
    last_waiting: Option<Vec<String>>,
    /// The hold baseline of the trajectory playing: the command when its prediction began.
    current_hold: Option<[f64; JOINT_COUNT]>,
    /// The robot's command at the last tick.
    commanded: Option<[f64; JOINT_COUNT]>,
    last_published: Option<[f64; JOINT_COUNT]>,
    /// Topics with a bad message already warned of.
    warned: std::collections::BTreeSet<String>,
    out_times: Vec<i64>,
    out_commands: Vec<[f64; JOINT_COUNT]>,
}

impl Node<'_> {
    /// Turns until `stop` is set or the duration is up.
    fn run(
        &mut self,
        stop: &AtomicBool,
        on_event: &mut dyn FnMut(DriveEvent),
    ) -> Result<(), Ros2Error> {
        while !stop.load(Ordering::Relaxed) {
            // Time first (simulated time moves only with /clock).
            self.read_clock()?;
            let Some(now) = self.clock.now() else {
                std::thread::sleep(Duration::from_millis(1));
                continue;
            };
            self.read_inputs(now)?;
            self.take_predictions();
            self.tick(now, on_event)?;
            self.publish(now)?;
            self.status(now, on_event)?;
            if let (Some(s), Some(t0)) = (self.opts.duration, self.started_at) {
                if (now - t0) as f64 / 1e9 >= s {
                    break;
                }
            }
            std::thread::sleep(Duration::from_micros(500));
        }
        Ok(())
    }

    /// The newest `/clock` as the simulated time.
    fn read_clock(&mut self) -> Result<(), Ros2Error> {
        if let Some((plan, reader)) = &self.clock_reader {
            while let Some(c) = reader.take()? {
                if let (Ok(v), Some(sim)) = (plan.decode(&c.cdr.0), &self.clock.sim) {
                    let t = v.get("clock").map(time_ns).unwrap_or(0);
                    sim.set(Some(t));
                }
            }
        }
        Ok(())
    }

    /// Every message that came, through import's per-message code, timed by its arrival.
    fn read_inputs(&mut self, now: i64) -> Result<(), Ros2Error> {
        for (i, reader) in &self.readers {
            while let Some(c) = reader.take()? {
                if c.ours {
                    continue;
                }
                self.received += 1;
                let msg = Message {
                    topic: &self.topics[*i],
                    log_time: now.max(0) as u64,
                    publish_time: now.max(0) as u64,
                    sequence: 0,
                    data: &c.cdr.0,
                    file: self.label,
                    offset: self.received,
                };
                match self.live.visit(&msg) {
                    Ok(Some((t, rgb))) => {
                        self.frames_seen += 1;
                        let side = self.m.image_size;
                        self.frames.push((t, resize(&rgb, side, side)));
                    }
                    Ok(None) => {}
                    Err(e) => {
                        self.report.bad_messages += 1;
                        if self.warned.insert(self.topics[*i].name.clone()) {
                            tracing::warn!(
                                "{e} (further bad messages of this topic counted, not shown)"
                            );
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// Finished predictions to the player (the newest wins).
    fn take_predictions(&mut self) {
        for d in self.worker.finished() {
            self.busy = false;
            self.latencies.push(d.ms);
            self.waits.push(d.waited_ms);
            self.period.latencies.push(d.ms);
            if self.player.submit(d.trajectory) {
                self.current_hold = Some(d.hold);
            }
        }
    }

    /// The tick: inputs held at its time, to the engine; a prediction if it is idle.
    fn tick(&mut self, now: i64, on_event: &mut dyn FnMut(DriveEvent)) -> Result<(), Ros2Error> {
        let (dt, m) = (self.dt, self.m);
        let due = *self.next_tick.get_or_insert(now);
        if now < due {
            return Ok(());
        }
        // The newest grid instant that has come: a late loop skips ticks, it does not hand
        // the engine old ones.
        let behind = (now - due) / dt;
        let tick_at = due + behind * dt;
        self.next_tick = Some(tick_at + dt);
        if self.started_at.is_some() {
            self.report.late_ticks += behind as usize;
        }
        if self.alone && self.started_at.is_none() {
            self.live.command_posture();
        }
        let needs_frame = m.use_images && self.frames_seen == 0;
        let tick = self.live.tick(tick_at).and_then(|row| {
            match (needs_frame, self.chosen.get("images")) {
                (true, Some(t)) => Err(Waiting(vec![format!("a camera frame ({t})")])),
                _ => Ok(row),
            }
        });
        let row = match tick {
            Ok(row) => row,
            Err(w) => {
                // Only the frames a first window can hold are kept while waiting.
                let seen = self.frames.partition_point(|(t, _)| *t <= tick_at);
                self.frames.drain(..seen.saturating_sub(m.image_history));
                if self.last_waiting.as_ref() != Some(&w.0) {
                    on_event(DriveEvent::Waiting(w.0.clone()));
                    self.last_waiting = Some(w.0);
                }
                return Ok(());
            }
        };
        if self.started_at.is_none() {
            self.started_at = Some(tick_at);
            self.report.waited_s = self.joined.elapsed().as_secs_f64();
            self.next_publish = tick_at;
            self.period.began = Some(Instant::now());
            on_event(DriveEvent::Started {
                topics: self.chosen.clone(),
            });
        }
        self.report.ticks += 1;
        self.commanded = Some(row.joint_command[0]);
        let seen = self.frames.partition_point(|(t, _)| *t <= tick_at);
        for (t, f) in self.frames.drain(..seen) {
            self.worker.frame(f, t);
        }
        let hold = row.joint_command[0];
        self.worker
            .tick(tick_at, hold, TickInput::from_ticks(&row, 0))?;
        if !self.busy {
            self.busy = true;
            self.worker.ask()?;
        }
        Ok(())
    }

    /// The command for now, on the publishing grid: the player's, or the last one held
    /// while the joint states are stale.
    fn publish(&mut self, now: i64) -> Result<(), Ros2Error> {
        if self.started_at.is_none() || now < self.next_publish {
            return Ok(());
        }
        self.next_publish = next_grid(self.next_publish, self.publish_dt, now);
        let stale_input = self
            .live
            .last_joint_state_ns()
            .is_none_or(|t| now - t > self.stale_ns);
        let executed = (!stale_input).then(|| self.player.step()).flatten();
        let command = match &executed {
            Some(e) => Some(e.command.map(|v| v as f64)),
            None if stale_input => self.last_published,
            None => None,
        };
        // Stamped with the instant on the grid it is for.
        let at = self.next_publish - self.publish_dt;
        let Some(c) = command else {
            self.count_stale_input(stale_input);
            return Ok(());
        };
        let data = self.commands.encode(&values::joint_command(
            at.max(0) as u64,
            self.names.clone(),
            &c,
        ))?;
        if let Err(e) = self.commands.writer.write(Cdr(data.clone())) {
            // Not fatal: the same grid instant is tried again at the next turn of the loop
            // (with the command for then), as often as it takes; counted when sent.
            self.report.write_errors += 1;
            self.period.write_errors += 1;
            if self.period.write_errors == 1 {
                tracing::warn!("{e} (retrying; failures counted in the status line)");
            }
            self.next_publish = at;
            return Ok(());
        }
        self.count_stale_input(stale_input);
        if let Some(e) = executed {
            self.period.stale_ticks += e.stale as usize;
            // Our own commands as the history score nothing: they are not the robot's but
            // ours, a tick late.
            if let (false, Some(robot)) = (self.own_history, &self.commanded) {
                let hold = self.current_hold.as_ref().unwrap_or(robot);
                self.report.score.add(&e, robot, hold);
            }
        }
        if self.own_history {
            let msg = Message {
                topic: &self.topics[self.history],
                log_time: now.max(0) as u64,
                publish_time: now.max(0) as u64,
                sequence: 0,
                data: &data,
                file: self.label,
                offset: 0,
            };
            self.live.visit(&msg)?;
        }
        if self.opts.output.is_some() {
            self.out_times.push(at);
            self.out_commands.push(c);
        }
        self.report.published += 1;
        self.period.published += 1;
        self.last_published = Some(c);
        Ok(())
    }

    fn count_stale_input(&mut self, stale: bool) {
        self.report.stale_input_ticks += stale as usize;
        self.period.stale_input_ticks += stale as usize;
    }

    /// Once a second: the status line and `/diagnostics`.
    fn status(&mut self, now: i64, on_event: &mut dyn FnMut(DriveEvent)) -> Result<(), Ros2Error> {
        if Instant::now() < self.next_status {
            return Ok(());
        }
        self.next_status += Duration::from_secs(1);
        if self.started_at.is_some() {
            let s = self.period.finish(self.player.dropped);
            let warn = s.stale_ticks + s.stale_input_ticks + s.write_errors > 0;
            if let Err(e) = self.diag.send(&diagnostics(now.max(0) as u64, &s, warn)) {
                // The status is for people; the commands go on without it.
                tracing::warn!("{e}");
            }
            on_event(DriveEvent::Status(s));
        }
        Ok(())
    }
}

/// The next grid instant after `now` (skipping those already past, not bunching them).
fn next_grid(at: i64, step: i64, now: i64) -> i64 {
    if at == i64::MIN {
        return now + step;
    }
    let behind = (now - at).max(0) / step;
    at + (behind + 1) * step
}

/// `builtin_interfaces/Time` as nanoseconds.
fn time_ns(v: &Value<'_>) -> i64 {
    let int = |k: &str| match v.get(k) {
        Some(Value::Int(x)) => *x,
        Some(Value::UInt(x)) => *x as i64,
        _ => 0,
    };
    int("sec") * 1_000_000_000 + int("nanosec")
}

/// Counts of one status period.
#[derive(Default)]
struct Period {
    began: Option<Instant>,
    published: usize,
    latencies: Vec<f64>,
    stale_ticks: usize,
    stale_input_ticks: usize,
    write_errors: usize,
    dropped_before: usize,
}

impl Period {
    fn finish(&mut self, dropped: usize) -> Status {
        let secs = self
            .began
            .map_or(1.0, |b| b.elapsed().as_secs_f64().max(1e-9));
        let s = Status {
            rate_hz: self.published as f64 / secs,
            latency_ms_p50: quantile(&mut self.latencies, 0.5),
            latency_ms_p99: quantile(&mut self.latencies, 0.99),
            dropped_points: dropped - self.dropped_before,
            stale_ticks: self.stale_ticks,
            stale_input_ticks: self.stale_input_ticks,
            write_errors: self.write_errors,
        };
        *self = Period {
            began: Some(Instant::now()),
            dropped_before: dropped,
            ..Period::default()
        };
        s
    }
}
