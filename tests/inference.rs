//! Distillation, the inference engine and replay: the engine fed tick by tick predicts what
//! the batch path predicts for the same window, frames are encoded once, a distilled
//! student stays close to its teacher, and replay writes what it executed.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use burn::module::Module;
use common::{import_fixtures, scratch};
use soccerdata::joints::JOINT_COUNT;
use soccerdata::model::ModelState;
use soccerdata::model::Normalization;
use soccerdata::model::{cpu, Config, SoccerDiffusion, Trained};
use soccerdata::model::{Engine, TickInput};
use soccerdata::store::Dataset;
use soccerdata::synth::Fixture;
use soccerdata::window::{Batch, Windows};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_soccerdata"))
}

fn run(cmd: &mut Command) -> String {
    let o = cmd.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

/// Two generated recordings with JPEG frames, imported.
fn dataset(dir: &Path, images: bool) -> (PathBuf, Vec<PathBuf>) {
    let bags: Vec<Fixture> = (1..=2u64)
        .map(|k| {
            let mut args = Fixture::new(dir.join(format!("walk{k}.mcap")));
            args.duration = 20.0;
            args.walk_s = 2.0 + k as f64;
            args.images = if images {
                soccerdata::synth::ImageKind::Jpeg
            } else {
                soccerdata::synth::ImageKind::None
            };
            args.start_sec += k * 1000;
            args
        })
        .collect();
    let out = import_fixtures(dir, &bags);
    (out, bags.into_iter().map(|a| a.output).collect())
}

/// An untrained model (random weights are as good as any for equivalence) with images.
fn random_model(images: bool) -> Trained {
    let mut config = Config::tiny();
    config.model.hidden = 32;
    config.model.use_images = images;
    config.model.image_size = 32;
    config.model.image_history = 3;
    config.model.history = 20;
    let d = cpu();
    d.seed(3);
    Trained {
        config: config.clone(),
        norm: Normalization::identity(config.model.orientation.dims()),
        net: SoccerDiffusion::new(&config.model, &d).valid(),
        state: ModelState::new(0),
        frozen: None,
    }
}

#[test]
fn the_engine_fed_live_predicts_what_the_window_predicts() {
    let dir = scratch("engine-equivalence");
    let (ds, _) = dataset(&dir, true);
    let ds = Arc::new(Dataset::open(&ds).unwrap());
    for (images, distilled) in [(true, false), (false, true)] {
        let mut trained = random_model(images);
        trained.state.distilled = distilled;
        let mut spec = trained.config.window_spec();
        spec.stride = 1;
        let windows = Windows::new(ds.clone(), spec).unwrap();
        let rec = &ds.recordings()[0];
        let tk = &rec.ticks;
        let mut engine = Engine::new(trained.clone(), Some(5), 7);
        // Feed ticks [0, i), each followed by the frames at or before it at their own times,
        // then predict at i; compare with the window at i through the batch path, same noise.
        let (mut pushed, mut frames) = (0usize, 0usize);
        for i in [7usize, 33, 260] {
            while pushed < i {
                engine.push_tick(TickInput::from_ticks(tk, pushed));
                while images && frames < rec.frames_until(tk.time_ns[pushed]) {
                    let px = ds.frame_rgb(0, frames as u32).unwrap();
                    assert!(engine.push_frame(&px, rec.frame_times_ns[frames]));
                    frames += 1;
                }
                pushed += 1;
            }
            engine.reseed(7);
            let got = engine.infer();
            let w = windows.window(0, i).unwrap();
            let want = trained.sample_batch(&Batch::stack(&[w]), Some(5), 7, &cpu());
            assert_eq!(got.len(), trained.config.model.target * JOINT_COUNT);
            let worst = got
                .iter()
                .zip(&want)
                .map(|(a, b)| (a - b).abs())
                .fold(0f32, f32::max);
            assert!(
                worst < 1e-4,
                "tick {i} (images {images}): differs by {worst}"
            );
        }
        if images {
            // Each frame went through the backbone once (plus the black padding).
            let distinct = rec.frames_until(tk.time_ns[259]);
            assert!(
                engine.frames_encoded() <= distinct + 1,
                "{} > {distinct} + 1",
                engine.frames_encoded()
            );
            let before = engine.frames_encoded();
            engine.infer();
            engine.infer();
            assert_eq!(
                engine.frames_encoded(),
                before,
                "predicting re-encoded frames"
            );
        }
    }
}

/// The camera's frame times as import orders them (publish time, the profile's source).
fn camera_times(bag: &Path, topic: &str) -> Vec<i64> {
    let bag = soccerdata::bag::Bag::open(bag).unwrap();
    let mut times = Vec::new();
    bag.read(&soccerdata::bag::Filter::topics([topic]), |m| {
        times.push(m.publish_time as i64);
        Ok::<_, soccerdata::bag::BagError>(soccerdata::bag::Flow::Continue)
    })
    .unwrap();
    times.sort();
    times
}

#[test]
fn the_engine_offered_every_camera_frame_keeps_the_frames_import_keeps() {
    let dir = scratch("engine-thinning");
    let mut bag = Fixture::new(dir.join("cam30.mcap"));
    bag.duration = 6.0;
    bag.camera_rate = 30.0;
    bag.images = soccerdata::synth::ImageKind::Jpeg;
    let ds = Dataset::open(import_fixtures(&dir, std::slice::from_ref(&bag))).unwrap();
    let rec = &ds.recordings()[0];
    let last = *rec.ticks.time_ns.last().unwrap();
    let mut engine = Engine::new(random_model(true), Some(1), 7);
    let frame = soccerdata::frame::Rgb {
        width: 32,
        height: 32,
        data: vec![90; 32 * 32 * 3],
    };
    let all = camera_times(&bag.output, "/camera/image_proc/compressed");
    // Import keeps from the frame the robot held at the origin to the last tick.
    let first = rec.frame_times_ns[0];
    let kept: Vec<i64> = all
        .iter()
        .copied()
        .filter(|&t| engine.push_frame(&frame, t))
        .filter(|t| (first..=last).contains(t))
        .collect();
    assert_eq!(kept, rec.frame_times_ns);
    let within = all.iter().filter(|t| (first..=last).contains(t)).count();
    assert!(
        kept.len() * 3 >= within - 2 && kept.len() * 3 <= within + 2,
        "{} kept of {within}",
        kept.len()
    );
}

#[test]
fn a_distilled_student_stays_close_to_its_teacher_and_replays_live() {
    let dir = scratch("distill");
    let (ds, bags) = dataset(&dir, false);
    let teacher = dir.join("teacher");
    run(bin()
        .arg("train")
        .arg(&ds)
        .args(["--config", "tiny", "--max-steps", "300", "-o"])
        .arg(&teacher));
    let student = dir.join("student");
    let out = run(bin()
        .arg("distill")
        .arg(&teacher)
        .arg(&ds)
        .args(["--max-steps", "150", "--json", "-o"])
        .arg(&student));
    let r: serde_json::Value = serde_json::from_str(&out).unwrap();
    eprintln!("distillation: {r}");
    let st = r["student_vs_teacher"].as_f64().unwrap();
    let tr = r["teacher_vs_recorded"].as_f64().unwrap();
    assert!(
        st < 0.5 * tr,
        "student strays {st} from a teacher {tr} off the recording"
    );
    let loaded = Trained::load(&student, &cpu()).unwrap();
    assert!(loaded.state.distilled);
    // The encoders are the teacher's, unchanged: the same latents.
    let t = Trained::load(&teacher, &cpu()).unwrap();
    let b = soccerdata::model::synthetic_batch(&t.config, 2, false, 1);
    let latents = |m: &Trained| {
        let x = m.norm.inputs(&b, false, &cpu());
        soccerdata::model::host(m.net.encode(&x).unwrap())
    };
    assert_eq!(latents(&t), latents(&loaded));

    // The student samples in one step from the CLI.
    let sample = |extra: &[&str]| -> serde_json::Value {
        let mut c = bin();
        c.arg("sample").arg(&student).arg(&ds);
        c.args(["--recording", "0", "--index", "300", "--json"])
            .args(extra);
        serde_json::from_str(&run(&mut c)).unwrap()
    };
    let v = sample(&["--steps", "30"]);
    assert_eq!(v["steps"], 1);
    // Several samples of one window, each from its own noise, grouped into modes.
    let v = sample(&["--samples", "8"]);
    let samples = v["samples"].as_array().unwrap();
    assert_eq!(samples.len(), 8);
    assert_ne!(samples[0], samples[1], "samples share their noise");
    assert_eq!(samples[0], v["trajectory"]);
    let shares: f64 = v["modes"]["modes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["share"].as_f64().unwrap())
        .sum::<f64>()
        + v["modes"]["between"].as_f64().unwrap();
    assert!((shares - 1.0).abs() < 1e-9, "{}", v["modes"]);

    // Replay writes one executed command per tick it executed, readable as a bag.
    let mcap = dir.join("replay.mcap");
    let r: serde_json::Value = serde_json::from_str(&run(bin()
        .arg("replay")
        .arg(&student)
        .arg(&bags[1])
        .args(["--profile", "bit-bots", "--json", "-o"])
        .arg(&mcap)))
    .unwrap();
    eprintln!("replay: {r}");
    let executed = r["executed_ticks"].as_u64().unwrap();
    assert!(executed > 900, "{r}");
    let bag = soccerdata::bag::Bag::open(&mcap).unwrap();
    let topic = bag.topic("/replay/command").unwrap();
    assert_eq!(topic.count, executed);
    assert!(r["latency_ms_p99"].as_f64().unwrap() > 0.0);
    assert!(r["executed_mse"].as_f64().unwrap().is_finite());

    // With a fake latency the executed points are known (ticks 20 ms apart; a prediction
    // starts at tick i, the first tick when the engine is idle, and its point k is for
    // tick i + k): 0 ms arrives at tick i + 1, which executes point 1 and starts the next;
    // 30 ms arrives at i + 2 (point 2), runs point 3 at i + 3, and is replaced at i + 4;
    // 250 ms arrives 13 ticks on, after all 10 points: every executed tick is stale.
    let replay = |latency: &str| -> serde_json::Value {
        serde_json::from_str(&run(bin()
            .arg("replay")
            .arg(&student)
            .arg(&bags[1])
            .args(["--profile", "bit-bots", "--max-seconds", "4", "--json"])
            .args(["--latency-ms", latency])))
        .unwrap()
    };
    let points = |r: &serde_json::Value| -> Vec<u64> {
        r["executed_points"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect()
    };
    let r = replay("0");
    let n = r["ticks"].as_u64().unwrap();
    assert_eq!(n, 200, "{r}");
    let p = points(&r);
    assert_eq!(p[1], n - 2, "{p:?}");
    assert_eq!(p.iter().sum::<u64>(), n - 2, "{p:?}");
    assert_eq!(r["dropped_points"].as_u64().unwrap(), n - 2);
    let r = replay("30");
    let p = points(&r);
    assert_eq!(p[2] + p[3], n - 3, "{p:?}");
    assert!(p[2].abs_diff(p[3]) <= 1, "{p:?}");
    assert_eq!(r["stale_ticks"].as_u64().unwrap(), 0);
    // Each trajectory executes point 2 once, on arrival, having dropped points 0 and 1.
    assert_eq!(r["dropped_points"].as_u64().unwrap(), 2 * p[2], "{r}");
    let r = replay("250");
    let p = points(&r);
    assert_eq!(p[9], r["stale_ticks"].as_u64().unwrap(), "{p:?}");
    assert_eq!(p[9], n - 14, "{p:?}");
}
