//! The shared image encoder (docs/model.md §2.1): uint8 frames -> ImageNet normalisation -> ViT -> CLS
//! token of the last hidden state. The projector that turns the CLS token into the latent lives
//! in `projector.rs`; the world model composes the two.

use burn::module::Param;
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;

use crate::config::EncoderConfig;
use crate::layers::{AttentionShape, TransformerBlock, learned};

/// ImageNet channel statistics, applied after scaling bytes to [0, 1].
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Raw dataset pixels (uint8, channels last) as the integer tensor the encoder takes, e.g.
/// `frames_tensor(bytes, [n, h, w, 3], &device)` or `[b, t, h, w, 3]` for training clips.
pub fn frames_tensor<const D: usize>(pixels: Vec<u8>, shape: [usize; D], device: &Device) -> Tensor<D, Int> {
    Tensor::from_data(burn::tensor::TensorData::new(pixels, shape), device)
}

/// uint8 frames [N, H, W, 3] (channels last, as stored) -> normalised float, same layout.
pub fn normalize_frames(frames: Tensor<4, Int>) -> Tensor<4> {
    let device = frames.device();
    let mean = Tensor::<1>::from_floats(IMAGENET_MEAN, &device).reshape([1, 1, 1, 3]);
    let std = Tensor::<1>::from_floats(IMAGENET_STD, &device).reshape([1, 1, 1, 3]);
    (frames.float() / 255.0 - mean) / std
}

/// A ViT without pooling: linear patch embedding (a conv with stride = kernel = patch), a CLS
/// token, learned positions for CLS + patches, pre-norm blocks, a final LayerNorm.
#[derive(Module, Debug)]
pub struct VitEncoder {
    pub patch_embed: Linear,
    pub cls_token: Param<Tensor<3>>,
    pub pos_embed: Param<Tensor<3>>,
    pub blocks: Vec<TransformerBlock>,
    pub norm: LayerNorm,
    patch_size: usize,
}

impl VitEncoder {
    pub fn new(c: &EncoderConfig, device: &Device) -> Self {
        let patches = (c.image_size / c.patch_size).pow(2);
        let shape = AttentionShape {
            width: c.width,
            heads: c.heads,
            head_dim: c.width / c.heads,
            qkv_bias: true,
            causal: false,
            dropout: 0.0,
        };
        Self {
            patch_embed: LinearConfig::new(3 * c.patch_size * c.patch_size, c.width).init(device),
            cls_token: learned([1, 1, c.width], device),
            pos_embed: learned([1, patches + 1, c.width], device),
            blocks: (0..c.depth)
                .map(|_| TransformerBlock::new(shape, c.mlp_dim, c.layer_norm_eps, device))
                .collect(),
            norm: LayerNormConfig::new(c.width)
                .with_epsilon(c.layer_norm_eps)
                .init(device),
            patch_size: c.patch_size,
        }
    }

    /// Normalised images [N, H, W, 3] -> patch rows [N, P, 3*p*p], each row ordered
    /// (channel, row-in-patch, column-in-patch) like a flattened conv kernel.
    fn patchify(&self, images: Tensor<4>) -> Tensor<3> {
        let [n, h, w, c] = images.dims();
        let p = self.patch_size;
        let (gh, gw) = (h / p, w / p);
        let x: Tensor<6> = images.reshape([n, gh, p, gw, p, c]);
        x.permute([0, 1, 3, 5, 2, 4]).reshape([n, gh * gw, c * p * p])
    }

    /// uint8 frames [N, H, W, 3] -> CLS token of the last hidden state [N, width].
    pub fn forward(&self, frames: Tensor<4, Int>) -> Tensor<2> {
        let tokens = self.patch_embed.forward(self.patchify(normalize_frames(frames)));
        let [n, _, width] = tokens.dims();
        let cls = self.cls_token.val().expand([n, 1, width]);
        let mut x = Tensor::cat(vec![cls, tokens], 1) + self.pos_embed.val();
        for block in &self.blocks {
            x = block.forward(x);
        }
        self.norm.forward(x).narrow(1, 0, 1).reshape([n, width])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;

    #[test]
    fn normalisation_is_imagenet() {
        let dev = Device::flex();
        let bytes: Vec<u8> = vec![0, 128, 255];
        let frames = frames_tensor(bytes, [1, 1, 1, 3], &dev);
        let got: Vec<f32> = normalize_frames(frames).into_data().try_into_vec::<f32>().unwrap();
        let want = [
            (0.0 - 0.485) / 0.229,
            (128.0 / 255.0 - 0.456) / 0.224,
            (1.0 - 0.406) / 0.225,
        ];
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-5, "{got:?}");
        }
    }

    #[test]
    fn patch_rows_follow_conv_kernel_order() {
        let dev = Device::flex();
        let c = EncoderConfig {
            image_size: 4,
            patch_size: 2,
            width: 4,
            depth: 0,
            heads: 1,
            mlp_dim: 4,
            layer_norm_eps: 1e-12,
        };
        let vit = VitEncoder::new(&c, &dev);
        // value = 100*y + 10*x + channel
        let vals: Vec<f32> = (0..4)
            .flat_map(|y| (0..4).flat_map(move |x| (0..3).map(move |ch| (100 * y + 10 * x + ch) as f32)))
            .collect();
        let img = Tensor::<4>::from_data(TensorData::new(vals, [1, 4, 4, 3]), &dev);
        let rows: Vec<f32> = vit.patchify(img).into_data().try_into_vec::<f32>().unwrap();
        // Patch 1 = top-right (y 0..2, x 2..4); its first entries are channel 0 at (0,2),(0,3),(1,2).
        assert_eq!(rows[12..15], [20.0, 30.0, 120.0]);
        // channel 1 block starts after 4 channel-0 values
        assert_eq!(rows[12 + 4], 21.0);
    }
}
