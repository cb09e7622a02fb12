//! The bodies of the fuzz targets (`fuzz/`), kept here so the crashing inputs they found run
//! as ordinary regression tests (`tests/fuzz_regressions.rs`) without libFuzzer.

use crate::bag::{Bag, BagError, DecodePlan, Filter, Flow, Projection, Registry};

/// The ros2msg parser on arbitrary text, then compiling every type it defined.
pub fn msgdef(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let mut reg = Registry::default();
    if reg.add_concatenated("fuzz/Root", text).is_ok() {
        let _ = reg.check_closed("fuzz/Root");
        let _ = DecodePlan::compile(&reg, "fuzz/Root");
    }
}

/// Schema text up to the first NUL, then a payload: decoded as a tree, re-encoded, and
/// through a projection of each top-level field.
pub fn cdr(data: &[u8]) {
    let split = data.iter().position(|&b| b == 0).unwrap_or(data.len());
    let (schema, payload) = data.split_at(split);
    let payload = payload.get(1..).unwrap_or(&[]);
    let Ok(text) = std::str::from_utf8(schema) else {
        return;
    };
    let mut reg = Registry::default();
    if reg.add_concatenated("fuzz/Root", text).is_err() {
        return;
    }
    let Ok(plan) = DecodePlan::compile(&reg, "fuzz/Root") else {
        return;
    };
    if let Ok(v) = plan.decode(payload) {
        let _ = plan.encode(&v);
    }
    let fields: Vec<String> = reg
        .get("fuzz/Root")
        .map(|d| d.fields.iter().map(|f| f.name.clone()).collect())
        .unwrap_or_default();
    for p in &fields {
        if let Ok(proj) = Projection::new(&plan, &[p.as_str()]) {
            let mut out = proj.output();
            let _ = proj.extract(payload, &mut out);
        }
    }
}

/// Arbitrary bytes as an MCAP (the magic prepended when the first byte is odd): opened,
/// every message decoded, and imported with the Bit-Bots profile.
pub fn bag(data: &[u8]) {
    let bytes = match data.first() {
        Some(b) if b & 1 == 1 => [mcap::MAGIC, &data[1..]].concat(),
        _ => data.to_vec(),
    };
    let Ok(bag) = Bag::from_mcap_bytes("fuzz.mcap", bytes) else {
        return;
    };
    let _ = bag.read(&Filter::default(), |m| {
        let _ = m.decode();
        Ok::<_, BagError>(Flow::Continue)
    });
    let Ok(profile) = crate::import::ImportProfile::load("bit-bots") else {
        return;
    };
    let options = crate::import::ImportOptions {
        images: false,
        ..Default::default()
    };
    if let Ok((c, resampled)) =
        crate::import::extract::read_streams(&bag, &profile, &options, &mut |_| {}, None)
    {
        let _ = resampled.recordings(&c, "fuzz");
    }
}

/// The import-profile parser on arbitrary text.
pub fn profile(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(p) = crate::import::ImportProfile::parse("fuzz.toml", text) {
        for name in p.joints.keys() {
            let _ = p.joint_index(name);
        }
    }
}
