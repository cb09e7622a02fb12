//! Model and training configuration, with the shipped presets (`tiny`, `default`, `paper`,
//! `sd-default`, `sd-larger`). A config file is JSON of the same shape; missing fields take the preset named
//! by its `base` field (`default` when absent).

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::backbone::Backbone;
use crate::model::diffusion::schedule::{NoiseSchedule, Prediction, Weighting};
use crate::model::ModelError;
use crate::window::{OrientationRep, Padding, WindowSpec};

/// The network: sizes of each encoder and of the decoder, and which modalities it sees.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Width of every token.
    pub hidden: usize,
    /// Attention heads of the history encoders and the decoder.
    pub heads: usize,
    /// Heads of the image-sequence transformer (`None`: `heads`). SoccerDiffusion's code
    /// uses 8 there and 4 everywhere else.
    #[serde(default)]
    pub image_heads: Option<usize>,
    /// Feed-forward width as a multiple of `hidden`.
    pub ff_mult: usize,
    pub dropout: f64,
    /// Ticks per patch in the history encoders.
    pub patch: usize,
    pub joint_layers: usize,
    pub command_layers: usize,
    pub rotation_layers: usize,
    /// Layers of the temporal transformer over image features.
    pub image_layers: usize,
    pub decoder_layers: usize,
    /// History length in 50 Hz ticks.
    pub history: usize,
    /// Predicted commands (the trajectory length F).
    pub target: usize,
    /// Frames of image history (10 Hz).
    pub image_history: usize,
    /// Side of the square frames fed to ResNet-18.
    pub image_size: u32,
    /// What ResNet-18 hands the image-sequence transformer: `None`, its global average pool
    /// (512 features); `Some(c)`, SoccerDiffusion's head: the pool replaced by a 1x1 conv to
    /// `c` channels, flattened (`c x 7 x 7` at 224 px).
    #[serde(default)]
    pub frame_channels: Option<usize>,
    /// Whether ResNet-18 learns (`trained`) or is frozen, its features stored by
    /// `soccerdata embed` (`frozen`; see [`ImageBackbone`]).
    #[serde(default)]
    pub image_backbone: ImageBackbone,
    /// The frozen backbone (`resnet18` or `dinov2-s14`), when `image_backbone` is `frozen`.
    #[serde(default)]
    pub frozen_backbone: Backbone,
    /// A frozen backbone's weights, by SHA-256 (hex): the stored features must have been
    /// made by them. `train --image-weights` fills it in; a config that names it trains
    /// only with those weights.
    #[serde(default)]
    pub frozen_weights_sha256: Option<String>,
    pub orientation: OrientationRep,
    pub use_joints: bool,
    pub use_commands: bool,
    pub use_rotation: bool,
    pub use_images: bool,
    pub use_game_state: bool,
    /// Diffusion steps of the DDPM schedule.
    pub diffusion_steps: usize,
    /// DDIM steps when sampling (a distilled model uses one).
    pub sample_steps: usize,
    /// DDIM's stochasticity: 0 deterministic (the default), 1 the DDPM posterior's noise
    /// at every step.
    #[serde(default)]
    pub sample_eta: f64,
    /// DDIM clips its `x0` estimate to +-this (normalised units: the training range is
    /// [-1, 1]); 0 = off.
    pub clip_sample: f64,
    /// What the decoder outputs: `sample` (the trajectory; the noise derived from it) or
    /// `epsilon` (the noise).
    #[serde(default)]
    pub prediction: Prediction,
    /// How each diffusion step's error is weighted: `plain` (the paper's), `min_snr` or
    /// `truncated_min_snr` (see `Weighting`).
    #[serde(default)]
    pub weighting: Weighting,
    /// The cap gamma of the min-SNR weightings.
    #[serde(default = "default_snr_gamma")]
    pub snr_gamma: f64,
}

/// Where a model's frame features come from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImageBackbone {
    /// ResNet-18 runs over the pixels in every training pass and learns with the rest.
    #[default]
    Trained,
    /// A backbone that never changes (`frozen_backbone`, its weights given to `train
    /// --image-weights` and copied into the model directory): training reads the features
    /// `soccerdata embed` stored with the same weights and skips the backbone; the
    /// inference engine encodes each new live frame with it once. A window's padded
    /// frames are zeros, in training and live alike.
    Frozen,
}

/// The optimisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub batch_size: usize,
    pub lr: f64,
    pub warmup_steps: usize,
    /// Training stops after this many optimizer steps (`--max-steps` overrides it).
    pub max_steps: usize,
    /// Or after this many passes over the training windows, when set (and no
    /// `--max-steps` is given).
    #[serde(default)]
    pub epochs: Option<usize>,
    pub weight_decay: f64,
    /// Each parameter's gradient is scaled down to at most this L2 norm (0 = off).
    pub grad_clip: f64,
    /// Exponential moving average of the weights (e.g. 0.999); `None` = off.
    pub ema: Option<f64>,
    /// Fraction of recordings held out for validation.
    pub validation: f64,
    /// Leave standing-still windows out of training.
    pub skip_still: bool,
    /// Ticks between training windows.
    pub stride: usize,
    /// Steps between validation passes (and checkpoints).
    pub eval_every: usize,
    /// Validation batches per pass.
    pub eval_batches: usize,
}

/// A whole run's configuration, saved with the model as `config.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The preset this config was derived from (informational once resolved).
    #[serde(default)]
    pub base: Option<String>,
    pub model: ModelConfig,
    pub train: TrainConfig,
}

impl Config {
    /// `tiny`: trains in minutes on two CPU cores (8000 steps: about six); no images.
    pub fn tiny() -> Config {
        Config {
            base: Some("tiny".into()),
            model: ModelConfig {
                hidden: 64,
                heads: 4,
                image_heads: None,
                ff_mult: 2,
                dropout: 0.0,
                patch: 5,
                joint_layers: 1,
                command_layers: 1,
                rotation_layers: 1,
                image_layers: 1,
                decoder_layers: 2,
                history: 100,
                target: 10,
                image_history: 10,
                image_size: 64,
                frame_channels: None,
                image_backbone: ImageBackbone::Trained,
                frozen_backbone: Backbone::Resnet18,
                frozen_weights_sha256: None,
                orientation: OrientationRep::Quaternion,
                use_joints: true,
                use_commands: true,
                use_rotation: true,
                use_images: false,
                use_game_state: true,
                diffusion_steps: 1000,
                sample_steps: 30,
                sample_eta: 0.0,
                clip_sample: 1.0,
                prediction: Prediction::Sample,
                weighting: Weighting::TruncatedMinSnr,
                snr_gamma: 5.0,
            },
            train: TrainConfig {
                batch_size: 32,
                lr: 1e-3,
                warmup_steps: 50,
                // The EMA and 8000 steps sample a two-future task as often as each future
                // happened (`tests/modes.rs`); at 1500 steps without the EMA half the
                // samples fell between the two.
                max_steps: 8000,
                epochs: None,
                weight_decay: 1e-4,
                grad_clip: 1.0,
                ema: Some(0.999),
                validation: 0.2,
                skip_still: false,
                stride: 2,
                eval_every: 250,
                eval_batches: 8,
            },
        }
    }

    /// `default`: SoccerDiffusion's default model (hidden 128, two-layer encoders, four-layer
    /// decoder, 100-tick histories, ten frames, a ten-step target).
    pub fn default_preset() -> Config {
        Config {
            base: Some("default".into()),
            model: ModelConfig {
                hidden: 128,
                heads: 4,
                ff_mult: 4,
                dropout: 0.1,
                joint_layers: 2,
                command_layers: 2,
                rotation_layers: 2,
                image_layers: 2,
                decoder_layers: 4,
                image_size: 224,
                use_images: true,
                ..Config::tiny().model
            },
            train: TrainConfig {
                batch_size: 16,
                lr: 1e-4,
                warmup_steps: 500,
                max_steps: 100_000,
                ema: Some(0.999),
                stride: 1,
                eval_every: 1000,
                ..Config::tiny().train
            },
        }
    }

    /// `paper`: the SoccerDiffusion paper's Table 2 (hidden 512, 8 heads, patch 5, axis-angle
    /// rotation, four-layer history encoders, two-layer image encoder, four-layer decoder,
    /// batch 256, lr 1e-4, cosine, 300 epochs, noise prediction with the plain MSE), with
    /// feed-forward = hidden as in SoccerDiffusion's code.
    pub fn paper() -> Config {
        Config {
            base: Some("paper".into()),
            model: ModelConfig {
                hidden: 512,
                heads: 8,
                ff_mult: 1,
                patch: 5,
                orientation: OrientationRep::AxisAngle,
                prediction: Prediction::Epsilon,
                weighting: Weighting::Plain,
                joint_layers: 4,
                command_layers: 4,
                rotation_layers: 4,
                image_layers: 2,
                decoder_layers: 4,
                ..Config::default_preset().model
            },
            train: TrainConfig {
                batch_size: 256,
                lr: 1e-4,
                epochs: Some(300),
                ..Config::default_preset().train
            },
        }
    }

    /// `sd-default`: SoccerDiffusion's published default model, shape for shape: hidden 128,
    /// feed-forward = hidden, 4 heads (8 in the image-sequence transformer), two-layer
    /// history encoders with patch 1 (100 tokens each), ResNet-18 with the 1x1 conv head to
    /// 32 channels, a one-layer image-sequence transformer, a four-layer decoder, quaternion
    /// orientation, noise prediction with the plain MSE. Training as `default`.
    pub fn sd_default() -> Config {
        Config {
            base: Some("sd-default".into()),
            model: ModelConfig {
                hidden: 128,
                heads: 4,
                image_heads: Some(8),
                ff_mult: 1,
                patch: 1,
                joint_layers: 2,
                command_layers: 2,
                rotation_layers: 2,
                image_layers: 1,
                decoder_layers: 4,
                frame_channels: Some(32),
                orientation: OrientationRep::Quaternion,
                prediction: Prediction::Epsilon,
                weighting: Weighting::Plain,
                ..Config::default_preset().model
            },
            train: Config::default_preset().train,
        }
    }

    /// `sd-larger`: SoccerDiffusion's larger model: `sd-default` at hidden 512 with
    /// four-layer history encoders and an eight-layer decoder.
    pub fn sd_larger() -> Config {
        let base = Config::sd_default();
        Config {
            base: Some("sd-larger".into()),
            model: ModelConfig {
                hidden: 512,
                joint_layers: 4,
                command_layers: 4,
                rotation_layers: 4,
                decoder_layers: 8,
                ..base.model
            },
            train: base.train,
        }
    }

    /// The names [`Config::preset`] knows.
    pub const PRESETS: [&'static str; 5] = ["tiny", "default", "paper", "sd-default", "sd-larger"];

    /// A preset by name.
    pub fn preset(name: &str) -> Option<Config> {
        match name {
            "tiny" => Some(Config::tiny()),
            "default" => Some(Config::default_preset()),
            "paper" => Some(Config::paper()),
            "sd-default" => Some(Config::sd_default()),
            "sd-larger" => Some(Config::sd_larger()),
            _ => None,
        }
    }

    /// A preset name or a JSON file: fields the file leaves out come from its `base` preset.
    pub fn resolve(name_or_path: &str) -> Result<Config, ModelError> {
        if let Some(c) = Config::preset(name_or_path) {
            return Ok(c);
        }
        let path = Path::new(name_or_path);
        if !path.exists() {
            return Err(ModelError::UnknownConfig {
                given: name_or_path.to_string(),
            });
        }
        let text = std::fs::read_to_string(path).map_err(|e| ModelError::io(path, e))?;
        Config::from_json(&text).map_err(|reason| ModelError::BadConfig {
            path: path.to_path_buf(),
            reason,
        })
    }

    /// Parse a config, filling what it leaves out from its `base` preset.
    pub fn from_json(text: &str) -> Result<Config, String> {
        let mut value: serde_json::Value = serde_json::from_str(text).map_err(|e| e.to_string())?;
        let base_name = value
            .get("base")
            .and_then(|b| b.as_str())
            .unwrap_or("default")
            .to_string();
        let base = Config::preset(&base_name).ok_or_else(|| {
            format!(
                "unknown base preset {base_name:?} (one of {})",
                Config::PRESETS.join(", ")
            )
        })?;
        let named = |field: &str| value.get("model").and_then(|m| m.get(field)).is_some();
        let (names_prediction, names_weighting) = (named("prediction"), named("weighting"));
        let mut merged = serde_json::to_value(&base).map_err(|e| e.to_string())?;
        merge(&mut merged, value.take());
        let mut config: Config = serde_json::from_value(merged).map_err(|e| e.to_string())?;
        let m = &mut config.model;
        // A weighting is chosen for a prediction: one that names only the prediction gets
        // that prediction's own, not the base's (chosen for the other).
        if names_prediction && !names_weighting {
            m.weighting = m.prediction.default_weighting();
        }
        if (m.prediction, m.weighting) == (Prediction::Epsilon, Weighting::TruncatedMinSnr) {
            return Err("prediction \"epsilon\" with weighting \"truncated_min_snr\" trains a policy \
                        worse than holding the last command (docs/model.md): use epsilon with \
                        \"plain\" (the paper's) or \"min_snr\", or \"sample\" with \"truncated_min_snr\""
                .into());
        }
        config.model.check()?;
        Ok(config)
    }

    /// The window spec that feeds this model.
    pub fn window_spec(&self) -> WindowSpec {
        let m = &self.model;
        WindowSpec {
            history: m.history,
            target: m.target,
            image_history: m.image_history,
            stride: self.train.stride.max(1),
            padding: Padding::Zeros,
            image_size: m.image_size,
            images: m.use_images && !m.frozen(),
            features: m.frozen(),
            orientation: m.orientation,
            skip_still: self.train.skip_still,
        }
    }
}

impl ModelConfig {
    /// Whether frames reach the model as a frozen backbone's features.
    pub fn frozen(&self) -> bool {
        self.use_images && self.image_backbone == ImageBackbone::Frozen
    }

    /// Heads of the image-sequence transformer.
    pub fn image_heads(&self) -> usize {
        self.image_heads.unwrap_or(self.heads)
    }

    /// Width of one frame's features, as ResNet-18's head hands them on (and as the
    /// inference engine caches them).
    pub fn frame_features(&self) -> usize {
        if self.frozen() {
            return self.frozen_backbone.dims();
        }
        match self.frame_channels {
            None => super::resnet::FEATURES,
            // Every stride-2 stage of ResNet-18 rounds up: 224 px -> 7 x 7.
            Some(c) => c * (self.image_size as usize).div_ceil(32).pow(2),
        }
    }

    /// Reject sizes the network cannot be built with.
    pub fn check(&self) -> Result<(), String> {
        if self.hidden == 0 || self.heads == 0 || !self.hidden.is_multiple_of(self.heads) {
            return Err(format!(
                "hidden ({}) must be a positive multiple of heads ({})",
                self.hidden, self.heads
            ));
        }
        let image_heads = self.image_heads();
        if image_heads == 0 || !self.hidden.is_multiple_of(image_heads) {
            return Err(format!(
                "hidden ({}) must be a positive multiple of image_heads ({image_heads})",
                self.hidden
            ));
        }
        if self.frame_channels == Some(0) {
            return Err("frame_channels must be positive".into());
        }
        if !self.hidden.is_multiple_of(2) {
            return Err("hidden must be even (sinusoidal embeddings)".into());
        }
        if self.patch == 0 || self.history == 0 || !self.history.is_multiple_of(self.patch) {
            return Err(format!(
                "history ({}) must be a positive multiple of patch ({})",
                self.history, self.patch
            ));
        }
        if self.target == 0 || self.diffusion_steps < 2 || self.sample_steps == 0 {
            return Err("target, diffusion_steps and sample_steps must be positive".into());
        }
        if self.use_images && (self.image_history == 0 || self.image_size < 32) {
            return Err("images need image_history >= 1 and image_size >= 32".into());
        }
        if self.frozen()
            && (self.frame_channels.is_some() || self.image_size != super::backbone::SIDE)
        {
            return Err(format!(
                "a frozen backbone hands on the features `soccerdata embed` stores, of {0} px \
                 frames: it needs frame_channels null and image_size {0}",
                super::backbone::SIDE
            ));
        }
        Ok(())
    }
}

fn default_snr_gamma() -> f64 {
    5.0
}

/// Overlay `patch` onto `base`, object by object.
fn merge(base: &mut serde_json::Value, patch: serde_json::Value) {
    match (base, patch) {
        (serde_json::Value::Object(b), serde_json::Value::Object(p)) => {
            for (k, v) in p {
                match b.get_mut(&k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

/// Built here, where a model's numbers are, so that the schedule knows nothing of models.
impl NoiseSchedule {
    /// The schedule a model was configured with.
    pub fn for_model(m: &ModelConfig) -> NoiseSchedule {
        let mut s = NoiseSchedule::squared_cosine(m.diffusion_steps);
        s.clip = (m.clip_sample > 0.0).then_some(m.clip_sample);
        s.prediction = m.prediction;
        s.weighting = m.weighting;
        s.snr_gamma = m.snr_gamma;
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_overrides_its_base() {
        let c = Config::from_json(r#"{"base": "tiny", "model": {"hidden": 32}}"#).unwrap();
        assert_eq!(c.model.hidden, 32);
        assert_eq!(c.model.decoder_layers, Config::tiny().model.decoder_layers);
        assert!(Config::from_json(r#"{"model": {"hiden": 32}}"#).is_err());
        assert!(Config::from_json(r#"{"model": {"hidden": 30, "heads": 4}}"#).is_err());
    }

    #[test]
    fn an_unknown_name_says_what_it_accepts() {
        let err = Config::resolve("no-such-config").unwrap_err().to_string();
        assert!(
            err.contains("no-such-config") && err.contains("tiny"),
            "{err}"
        );
    }

    /// The shorter half of the shipped-defaults test: `tests/modes.rs` (ignored, 21
    /// minutes a core) trains `tiny` exactly as shipped and measures its mode shares; this
    /// holds the preset to what it measured.
    #[test]
    fn every_preset_trains_with_the_ema_and_tiny_for_8000_steps() {
        let tiny = Config::tiny();
        assert_eq!((tiny.train.ema, tiny.train.max_steps), (Some(0.999), 8000));
        for c in [
            Config::default_preset(),
            Config::paper(),
            Config::sd_default(),
        ] {
            assert_eq!(c.train.ema, Some(0.999), "{:?}", c.base);
        }
    }

    /// `paper` against the SoccerDiffusion paper's Table 2 (and its code's feed-forward width).
    #[test]
    fn paper_is_the_papers_table_2() {
        let c = Config::paper();
        let m = &c.model;
        assert_eq!((m.hidden, m.heads, m.ff_mult, m.patch), (512, 8, 1, 5));
        assert_eq!(m.orientation, OrientationRep::AxisAngle);
        assert_eq!(
            (m.joint_layers, m.command_layers, m.rotation_layers),
            (4, 4, 4)
        );
        assert_eq!((m.image_layers, m.decoder_layers), (2, 4));
        assert_eq!((m.history, m.target, m.image_history), (100, 10, 10));
        assert_eq!((m.diffusion_steps, m.sample_steps), (1000, 30));
        assert_eq!(m.prediction, Prediction::Epsilon);
        assert_eq!(m.weighting, Weighting::Plain);
        assert!(m.use_images && m.image_size == 224);
        let t = &c.train;
        assert_eq!((t.batch_size, t.lr, t.epochs), (256, 1e-4, Some(300)));
    }

    #[test]
    fn weightings_read_as_named() {
        let c = Config::from_json(
            r#"{"base": "tiny", "model": {"prediction": "epsilon", "weighting": "min_snr", "snr_gamma": 3}}"#,
        )
        .unwrap();
        assert_eq!(
            (c.model.weighting, c.model.snr_gamma),
            (Weighting::MinSnr, 3.0)
        );
        assert_eq!(c.model.prediction, Prediction::Epsilon);
        let c = Config::from_json(r#"{"base": "tiny", "model": {"weighting": "plain"}}"#).unwrap();
        assert_eq!(c.model.weighting, Weighting::Plain);
    }

    /// Naming only the prediction brings that prediction's own weighting; the pair measured
    /// to fail is refused with the pairs to use.
    #[test]
    fn the_weighting_follows_the_prediction() {
        let c =
            Config::from_json(r#"{"base": "tiny", "model": {"prediction": "epsilon"}}"#).unwrap();
        assert_eq!(
            (c.model.prediction, c.model.weighting),
            (Prediction::Epsilon, Weighting::Plain)
        );
        let c =
            Config::from_json(r#"{"base": "paper", "model": {"prediction": "sample"}}"#).unwrap();
        assert_eq!(c.model.weighting, Weighting::TruncatedMinSnr);
        // Unnamed, the base's pair stays.
        let c = Config::from_json(r#"{"base": "tiny", "model": {"hidden": 32}}"#).unwrap();
        assert_eq!(c.model.weighting, Weighting::TruncatedMinSnr);
        let e = Config::from_json(
            r#"{"base": "tiny", "model": {"prediction": "epsilon", "weighting": "truncated_min_snr"}}"#,
        )
        .unwrap_err();
        assert!(e.contains("\"plain\""), "{e}");
    }

    /// `sd-default` and `sd-larger` against SoccerDiffusion's published model code.
    #[test]
    fn sd_presets_are_soccerdiffusions_shapes() {
        for (c, hidden, encoders, decoder) in [
            (Config::sd_default(), 128, 2, 4),
            (Config::sd_larger(), 512, 4, 8),
        ] {
            let m = &c.model;
            assert_eq!(
                (m.hidden, m.ff_mult, m.patch, m.dropout),
                (hidden, 1, 1, 0.1)
            );
            assert_eq!((m.heads, m.image_heads()), (4, 8));
            assert_eq!(
                (m.joint_layers, m.command_layers, m.rotation_layers),
                (encoders, encoders, encoders)
            );
            assert_eq!((m.image_layers, m.decoder_layers), (1, decoder));
            assert_eq!(m.frame_features(), 32 * 7 * 7);
            assert_eq!(m.orientation, OrientationRep::Quaternion);
            assert_eq!(m.prediction, Prediction::Epsilon);
        }
    }

    #[test]
    fn presets_are_valid() {
        for name in Config::PRESETS {
            let c = Config::preset(name).unwrap();
            c.model.check().unwrap();
            assert_eq!(c.base.as_deref(), Some(name));
        }
    }
}
