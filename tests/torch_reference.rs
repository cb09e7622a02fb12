//! Our network against a PyTorch implementation of it (`bench/torch_reference.py`, torch
//! from the package registry): the reference loads each preset's `model.safetensors` by our
//! names, strictly, and must compute our outputs on the same inputs.

use crate::common;

use std::process::Command;

#[test]
fn pytorch_computes_our_outputs_from_our_weights_for_every_preset() {
    let scratch = common::scratch("torch-reference");
    let out = Command::new(env!("CARGO_BIN_EXE_soccerdata"))
        .args(["bench", "vs-torch", "--check-only", "--json", "--python"])
        .arg(common::torch_interpreter())
        .arg("--scratch")
        .arg(&scratch)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let checks = report["checks"].as_array().unwrap();
    let presets: Vec<&str> = checks.iter().filter_map(|c| c["preset"].as_str()).collect();
    assert_eq!(
        presets,
        ["tiny", "default", "paper", "sd-default", "sd-larger"]
    );
    for c in checks {
        let worst = c["worst"].as_f64().unwrap();
        assert!(worst <= 1e-4, "{c}");
        // Latents and decoder output always; frame features where the preset sees images.
        let names: Vec<&str> = c["outputs"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|o| o[0].as_str())
            .collect();
        let images = c["images"].as_bool().unwrap();
        assert_eq!(names.contains(&"frame_features"), images, "{c}");
        assert!(
            names.contains(&"latents") && names.contains(&"output"),
            "{c}"
        );
    }
}
