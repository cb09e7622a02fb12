//! `play`: a recorded bag published over ROS 2 in real time (or scaled), each message as
//! the CDR bytes it was recorded as, on its own topic and type, so `drive` (or any ROS 2
//! tool) can listen to a recording as if to a robot.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use super::dds::{Cdr, Delivery, Domain, Writer};
use super::Ros2Error;
use crate::bag::{values, Bag, Filter, Flow, MsgLibrary, OpenOptions};

#[derive(Debug, Clone)]
pub struct PlayOptions {
    pub domain_id: u16,
    /// Playback speed: 2.0 plays twice as fast.
    pub rate: f64,
    /// Only these topics (all when empty).
    pub topics: Vec<String>,
    /// Not these topics.
    pub exclude: Vec<String>,
    /// Stop after this many seconds of the recording.
    pub duration: Option<f64>,
    /// Before the first message, wait until each of these topics has a subscriber.
    pub wait_for: Vec<String>,
    /// Publish the recording's time on `/clock` at this rate (for `use_sim_time`).
    pub clock_hz: Option<f64>,
    pub msg_paths: Vec<PathBuf>,
}

impl Default for PlayOptions {
    fn default() -> Self {
        PlayOptions {
            domain_id: 0,
            rate: 1.0,
            topics: Vec::new(),
            exclude: Vec::new(),
            duration: None,
            wait_for: Vec::new(),
            clock_hz: None,
            msg_paths: Vec::new(),
        }
    }
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct PlayReport {
    pub bag: PathBuf,
    pub messages: u64,
    /// Messages per topic.
    pub topics: std::collections::BTreeMap<String, u64>,
    /// Recorded seconds played.
    pub seconds: f64,
    /// Wall seconds it took.
    pub wall_seconds: f64,
    /// The most any message was published after its time (ms): how well the pace held.
    pub max_late_ms: f64,
    /// When the first message went out: the system clock, nanoseconds since the epoch.
    pub first_sent_ns: Option<i64>,
}

impl std::fmt::Display for PlayReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: {} messages on {} topics, {:.2} s of recording in {:.2} s (at most {:.1} ms late)",
            self.bag.display(),
            self.messages,
            self.topics.len(),
            self.seconds,
            self.wall_seconds,
            self.max_late_ms
        )
    }
}

/// Publishes `bag` until it ends, the duration is played or `stop` is set.
pub fn play(
    bag_path: &Path,
    opts: &PlayOptions,
    stop: &AtomicBool,
) -> Result<PlayReport, Ros2Error> {
    if !(opts.rate > 0.0 && opts.rate.is_finite()) {
        return Err(Ros2Error::Usage(format!(
            "--rate {} is not a positive speed",
            opts.rate
        )));
    }
    if let Some(hz) = opts.clock_hz.filter(|hz| !(*hz >= 1.0 && *hz <= 10_000.0)) {
        return Err(Ros2Error::Usage(format!(
            "--clock {hz}: a clock rate from 1 to 10000 Hz"
        )));
    }
    let bag = Bag::open_with(
        bag_path,
        &OpenOptions {
            msg_paths: opts.msg_paths.clone(),
        },
    )?;
    let domain = Domain::join(opts.domain_id, "soccerdata_play")?;
    let wanted = |t: &str| {
        (opts.topics.is_empty() || opts.topics.iter().any(|x| x == t))
            && !opts.exclude.iter().any(|x| x == t)
    };
    let mut writers: Vec<Option<Writer>> = Vec::new();
    for t in bag.topics() {
        let w = if wanted(&t.name) && t.decoder.is_ok() && t.message_encoding == "cdr" {
            Some(domain.writer(&t.name, &t.type_name, Delivery::Reliable { depth: 64 })?)
        } else {
            None
        };
        writers.push(w);
    }
    let clock = match opts.clock_hz {
        Some(_) => Some(ClockWriter::new(&domain)?),
        None => None,
    };
    for name in &opts.wait_for {
        tracing::info!("waiting for a subscriber of {name}");
        while domain.subscribers(name) == 0 {
            if stop.load(Ordering::Relaxed) {
                return Err(Ros2Error::Stopped);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    // The recording's start: its first message (the summary's statistics may be absent).
    let mut first: Option<u64> = None;
    let duration_ns = opts.duration.map(|s| (s.max(0.0) * 1e9) as u64);
    let began = Instant::now();
    let at = |first: u64, t: u64| {
        began + Duration::from_secs_f64((t.saturating_sub(first)) as f64 / 1e9 / opts.rate)
    };
    let mut report = PlayReport {
        bag: bag_path.to_path_buf(),
        messages: 0,
        topics: Default::default(),
        seconds: 0.0,
        wall_seconds: 0.0,
        max_late_ms: 0.0,
        first_sent_ns: None,
    };
    let clock_step = opts.clock_hz.map(|hz| (1e9 / hz) as u64);
    let mut next_clock = None;
    bag.read(&Filter::default(), |m| -> Result<Flow, Ros2Error> {
        let ti = bag
            .topics()
            .iter()
            .position(|t| std::ptr::eq(t, m.topic))
            .unwrap_or(usize::MAX);
        let Some(Some(w)) = writers.get(ti) else {
            return Ok(Flow::Continue);
        };
        let t0 = *first.get_or_insert(m.log_time);
        if duration_ns.is_some_and(|d| m.log_time.saturating_sub(t0) > d) {
            return Ok(Flow::Stop);
        }
        // /clock ticks up to this message's time, each at its own instant.
        if let (Some(c), Some(step)) = (&clock, clock_step) {
            let next = next_clock.get_or_insert(t0);
            while *next <= m.log_time {
                if sleep_until(at(t0, *next), stop) {
                    return Ok(Flow::Stop);
                }
                c.write(*next)?;
                *next += step;
            }
        }
        if sleep_until(at(t0, m.log_time), stop) {
            return Ok(Flow::Stop);
        }
        let late = Instant::now().saturating_duration_since(at(t0, m.log_time));
        report.max_late_ms = report.max_late_ms.max(late.as_secs_f64() * 1e3);
        if let Err(e) = w.write(Cdr(m.data.to_vec())) {
            tracing::warn!("{}: message at offset {}: {e}", m.file.display(), m.offset);
            return Ok(Flow::Continue);
        }
        if report.first_sent_ns.is_none() {
            report.first_sent_ns = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .ok()
                .map(|d| d.as_nanos() as i64);
        }
        report.messages += 1;
        *report.topics.entry(m.topic.name.clone()).or_insert(0) += 1;
        report.seconds = report
            .seconds
            .max(m.log_time.saturating_sub(t0) as f64 / 1e9);
        Ok(Flow::Continue)
    })?;
    // Reliable readers get the tail before the writers go.
    for w in writers.iter().flatten() {
        w.flush(Duration::from_millis(500));
    }
    report.wall_seconds = began.elapsed().as_secs_f64();
    Ok(report)
}

/// Sleeps until `t` in short steps, watching `stop`; true when stopped.
fn sleep_until(t: Instant, stop: &AtomicBool) -> bool {
    loop {
        if stop.load(Ordering::Relaxed) {
            return true;
        }
        let now = Instant::now();
        if now >= t {
            return false;
        }
        std::thread::sleep((t - now).min(Duration::from_millis(50)));
    }
}

/// `/clock` (`rosgraph_msgs/msg/Clock`): the recording's time, for nodes on `use_sim_time`.
struct ClockWriter {
    writer: Writer,
    plan: crate::bag::DecodePlan,
}

impl ClockWriter {
    fn new(domain: &Domain) -> Result<Self, Ros2Error> {
        let lib = MsgLibrary::with_paths(&[]);
        let plan = crate::bag::DecodePlan::compile(&lib.registry, CLOCK_TYPE)?;
        let writer = domain.writer("/clock", CLOCK_TYPE, Delivery::Reliable { depth: 1 })?;
        Ok(ClockWriter { writer, plan })
    }

    fn write(&self, t_ns: u64) -> Result<(), Ros2Error> {
        let v = crate::bag::Value::Struct(vec![("clock", values::time(t_ns))]);
        let data = self.plan.encode(&v).map_err(|e| Ros2Error::Encode {
            topic: "/clock".into(),
            source: e,
        })?;
        Ok(self.writer.write(Cdr(data))?)
    }
}

pub const CLOCK_TYPE: &str = "rosgraph_msgs/msg/Clock";
