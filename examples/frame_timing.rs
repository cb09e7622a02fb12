use soccerdata::import::frame::*;
use std::time::Instant;
fn main() {
    let mut bgr = Vec::new();
    soccerdata::synth::paint_frame(3, &mut bgr);
    let n = 50;
    let t = Instant::now();
    let mut rgb = None;
    for _ in 0..n {
        rgb = Some(raw_to_rgb("bgr8", 512, 384, 1536, &bgr).unwrap());
    }
    println!(
        "to_rgb  {:.2} ms",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
    let rgb = rgb.unwrap();
    let t = Instant::now();
    let mut small = None;
    for _ in 0..n {
        small = Some(resize(&rgb, 480, 480));
    }
    println!(
        "resize  {:.2} ms",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
    let small = small.unwrap();
    let t = Instant::now();
    let mut len = 0;
    for _ in 0..n {
        len = encode_jpeg(&small, 90).unwrap().len();
    }
    println!(
        "jpeg90  {:.2} ms ({len} bytes)",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
    let t = Instant::now();
    for _ in 0..n {
        std::hint::black_box(bgr.to_vec());
    }
    println!(
        "copy    {:.2} ms",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
}
