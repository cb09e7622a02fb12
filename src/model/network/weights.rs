//! torchvision's ResNet-18 weights into our modules.

use std::path::Path;

use burn::module::Module;
use burn::store::{KeyRemapper, ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore};

use super::net::SoccerDiffusion;
use super::resnet::ResNet18;
use crate::model::ModelError;

/// Load ImageNet ResNet-18 weights (torchvision names, e.g. exported with
/// `safetensors.torch.save_file(torchvision.models.resnet18(weights=...).state_dict(), F)`)
/// into the image backbone. Returns how many tensors were applied.
pub fn load_image_weights(net: &mut SoccerDiffusion, path: &Path) -> Result<usize, ModelError> {
    let Some(backbone) = net.images.as_ref().and_then(|i| i.backbone.as_ref()) else {
        return Err(ModelError::NoImageBackbone {
            path: path.to_path_buf(),
        });
    };
    let expected = backbone.num_params();
    load_torchvision_resnet(net, "images.backbone.", expected, path)
}

/// [`load_image_weights`] into a ResNet-18 of its own (`soccerdata embed`'s backbone).
pub fn load_resnet18(backbone: &mut ResNet18, path: &Path) -> Result<usize, ModelError> {
    let expected = backbone.num_params();
    load_torchvision_resnet(backbone, "", expected, path)
}

/// torchvision's ResNet-18 tensors into the backbone at `prefix` of `module` (`fc` and
/// anything else outside it are left out); an error unless some applied and none failed.
fn load_torchvision_resnet<M: Module>(
    module: &mut M,
    prefix: &str,
    expected: usize,
    path: &Path,
) -> Result<usize, ModelError> {
    let remap = KeyRemapper::from_patterns(vec![
        (
            r"^(conv1|bn1|layer[1-4])\.",
            format!("{prefix}$1.").as_str(),
        ),
        (r"\.downsample\.0\.", ".downsample.conv."),
        (r"\.downsample\.1\.", ".downsample.bn."),
    ])
    .map_err(|e| ModelError::checkpoint(path, e))?;
    let mut store = SafetensorsStore::from_file(path)
        .with_from_adapter(PyTorchToBurnAdapter)
        .remap(remap)
        .allow_partial(true);
    let result = module
        .load_from(&mut store)
        .map_err(|e| ModelError::checkpoint(path, e))?;
    let ours = |k: &&String| {
        k.starts_with(prefix)
            && ["conv1.", "bn1.", "layer"]
                .iter()
                .any(|s| k[prefix.len()..].starts_with(s))
    };
    let applied = result.applied.iter().filter(ours).count();
    if applied == 0 || !result.errors.is_empty() {
        return Err(ModelError::checkpoint(
            path,
            format!(
                "no ResNet-18 tensors applied ({} errors); expected torchvision names like layer1.0.conv1.weight ({expected} parameters)",
                result.errors.len()
            ),
        ));
    }
    Ok(applied)
}
