//! A model directory: `config.json`, `normalization.json`, `model.safetensors` (PyTorch
//! layout: linear weights `[out, in]`, norms as `weight`/`bias`), `optimizer.bpk` while
//! training, and `state.json` (step, loss history) written last. Every file goes through a
//! temporary file and a rename, so an interrupted save leaves the previous checkpoint whole.

use std::path::Path;
use std::sync::Arc;

use burn::module::Module;
use burn::store::{BurnToPyTorchAdapter, ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore};
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::model::inference::frozen::{sha256_file, FrozenBackbone};
use crate::model::network::config::Config;
use crate::model::network::inputs::Normalization;
use crate::model::network::net::SoccerDiffusion;
use crate::model::ModelError;
use crate::store::write_atomic;

pub const WEIGHTS: &str = "model.safetensors";
pub const OPTIMIZER: &str = "optimizer.bpk";
const FORMAT: &str = "soccerdata-model/1";

/// One point of the loss curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LossPoint {
    pub step: usize,
    pub train: f64,
    pub validation: Option<f64>,
    pub lr: f64,
}

/// What a model directory says about how it was made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelState {
    pub format: String,
    /// Optimizer steps taken.
    pub step: usize,
    /// One-step student (samples with one decoder pass from pure noise).
    pub distilled: bool,
    pub seed: u64,
    pub losses: Vec<LossPoint>,
    pub train_recordings: Vec<String>,
    pub validation_recordings: Vec<String>,
}

impl ModelState {
    pub fn new(seed: u64) -> ModelState {
        ModelState {
            format: FORMAT.into(),
            step: 0,
            distilled: false,
            seed,
            losses: Vec::new(),
            train_recordings: Vec::new(),
            validation_recordings: Vec::new(),
        }
    }
}

/// A loaded model with everything needed to run it.
#[derive(Debug, Clone)]
pub struct Trained {
    pub config: Config,
    pub norm: Normalization,
    pub net: SoccerDiffusion,
    pub state: ModelState,
    /// A frozen image backbone (`image_backbone: frozen`): not part of `net`, kept in the
    /// model directory as `backbone.safetensors`, the weights file it was trained with.
    pub frozen: Option<Arc<FrozenBackbone>>,
}

/// A frozen backbone's weights in a model directory.
const BACKBONE: &str = "backbone.safetensors";

fn json<T: Serialize>(dir: &Path, name: &str, value: &T) -> Result<(), ModelError> {
    let path = dir.join(name);
    let text = serde_json::to_string_pretty(value).map_err(|e| ModelError::checkpoint(&path, e))?;
    write_atomic(&path, text.as_bytes()).map_err(|e| ModelError::checkpoint(&path, e))
}

fn read_json<T: for<'de> Deserialize<'de>>(dir: &Path, name: &str) -> Result<T, ModelError> {
    let path = dir.join(name);
    let text = std::fs::read_to_string(&path).map_err(|e| ModelError::io(&path, e))?;
    serde_json::from_str(&text).map_err(|e| ModelError::checkpoint(&path, e))
}

/// The network's weights as safetensors bytes, in PyTorch layout.
pub fn weights_bytes(net: &SoccerDiffusion, path: &Path) -> Result<Vec<u8>, ModelError> {
    let mut store = SafetensorsStore::from_bytes(None)
        .with_to_adapter(BurnToPyTorchAdapter)
        // One metadata key: burn's defaults sit in a hash map, whose order would make two
        // saves of the same weights differ byte-wise.
        .clear_metadata()
        .metadata("format", FORMAT);
    net.save_into(&mut store)
        .map_err(|e| ModelError::checkpoint(path, e))?;
    store
        .get_bytes()
        .map_err(|e| ModelError::checkpoint(path, e))
}

impl Trained {
    /// Write the whole directory; `state.json` goes last and marks the checkpoint complete.
    pub fn save(&self, dir: &Path) -> Result<(), ModelError> {
        std::fs::create_dir_all(dir).map_err(|e| ModelError::io(dir, e))?;
        json(dir, "config.json", &self.config)?;
        json(dir, "normalization.json", &self.norm)?;
        let path = dir.join(WEIGHTS);
        let bytes = weights_bytes(&self.net, &path)?;
        write_atomic(&path, &bytes).map_err(|e| ModelError::checkpoint(&path, e))?;
        if let Some(frozen) = &self.frozen {
            let path = dir.join(BACKBONE);
            let kept = path.exists() && sha256_file(&path)? == frozen.info().weights_sha256;
            if !kept {
                let source = frozen.source();
                let bytes = std::fs::read(source).map_err(|e| ModelError::io(source, e))?;
                write_atomic(&path, &bytes).map_err(|e| ModelError::checkpoint(&path, e))?;
            }
        }
        json(dir, "state.json", &self.state)
    }

    /// Load a model directory onto `device`.
    pub fn load(dir: &Path, device: &Device) -> Result<Trained, ModelError> {
        let config: Config = read_json(dir, "config.json")?;
        config
            .model
            .check()
            .map_err(|e| ModelError::checkpoint(&dir.join("config.json"), e))?;
        let norm: Normalization = read_json(dir, "normalization.json")?;
        let state: ModelState = read_json(dir, "state.json")?;
        if state.format != FORMAT {
            return Err(ModelError::checkpoint(
                &dir.join("state.json"),
                format!("format {:?}, expected {FORMAT:?}", state.format),
            ));
        }
        let mut net = SoccerDiffusion::new(&config.model, device);
        let path = dir.join(WEIGHTS);
        let bytes = std::fs::read(&path).map_err(|e| ModelError::io(&path, e))?;
        let mut store =
            SafetensorsStore::from_bytes(Some(bytes)).with_from_adapter(PyTorchToBurnAdapter);
        let result = net
            .load_from(&mut store)
            .map_err(|e| ModelError::checkpoint(&path, e))?;
        if !result.errors.is_empty() || !result.missing.is_empty() {
            return Err(ModelError::checkpoint(
                &path,
                format!(
                    "weights do not fit config.json: {} missing (first {:?}), {} errors",
                    result.missing.len(),
                    result.missing.first().map(|m| &m.0),
                    result.errors.len()
                ),
            ));
        }
        let frozen = match config.model.frozen() {
            true => Some(Arc::new(load_frozen(dir, &config)?)),
            false => None,
        };
        Ok(Trained {
            config,
            norm,
            net: net.valid(),
            state,
            frozen,
        })
    }
}

/// A model directory's frozen backbone, its weights those the config names.
fn load_frozen(dir: &Path, config: &Config) -> Result<FrozenBackbone, ModelError> {
    let m = &config.model;
    let backbone = FrozenBackbone::load(m.frozen_backbone, &dir.join(BACKBONE))?;
    let found = &backbone.info().weights_sha256;
    match &m.frozen_weights_sha256 {
        Some(expected) if expected == found => Ok(backbone),
        expected => Err(ModelError::FrozenWeightsDiffer {
            path: dir.join(BACKBONE),
            expected: expected.clone().unwrap_or_else(|| "none".into()),
            found: found.clone(),
        }),
    }
}
