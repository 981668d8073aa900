//! The decoder: latent -> Linear -> [C, 4, 4] -> (nearest x2 upsample -> 3x3 conv -> GELU)
//! until the image size -> 3x3 conv, plus a learned per-pixel bias image -> sigmoid, an RGB
//! image in [0, 1]. Nearest upsampling followed by a conv avoids the checkerboard artefacts of
//! strided transposed convolutions. The bias image starts at the logit of the training set's
//! mean frame, so the decoder begins at the mean-image baseline and its short CPU training
//! is spent on what the latent adds (the agent, the block), not on painting the background.

use burn::module::Param;
use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{gelu, sigmoid};
use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};

/// Shape of the decoder: derived from the latent width and the image size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct DecoderConfig {
    pub latent_dim: usize,
    pub image_size: usize,
    /// Channels at the 4x4 base; halved (down to `min_channels`) at every upsampling.
    pub base_channels: usize,
    pub min_channels: usize,
}

impl DecoderConfig {
    /// A decoder for `image_size` px frames; the size must be 4 * 2^k (k >= 0).
    pub fn new(latent_dim: usize, image_size: usize) -> Result<Self, String> {
        if image_size < 4 || !image_size.is_multiple_of(4) || !(image_size / 4).is_power_of_two() {
            return Err(format!(
                "the decoder needs an image size of 4 * 2^k px, got {image_size}"
            ));
        }
        Ok(DecoderConfig {
            latent_dim,
            image_size,
            base_channels: 64,
            min_channels: 16,
        })
    }

    /// Number of x2 upsampling stages from 4x4.
    pub fn stages(&self) -> usize {
        (self.image_size / 4).trailing_zeros() as usize
    }

    fn channels(&self, stage: usize) -> usize {
        (self.base_channels >> stage).max(self.min_channels)
    }
}

#[derive(Module, Debug)]
pub struct ConvDecoder {
    pub fc: Linear,
    pub convs: Vec<Conv2d>,
    pub out: Conv2d,
    /// [3, S, S] logits added before the sigmoid.
    pub bias_image: Param<Tensor<3>>,
    base_channels: usize,
}

fn conv3x3(c_in: usize, c_out: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([c_in, c_out], [3, 3])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .init(device)
}

impl ConvDecoder {
    pub fn new(c: &DecoderConfig, device: &Device) -> Self {
        let convs = (0..c.stages())
            .map(|s| conv3x3(c.channels(s), c.channels(s + 1), device))
            .collect();
        ConvDecoder {
            fc: LinearConfig::new(c.latent_dim, c.base_channels * 16).init(device),
            convs,
            out: conv3x3(c.channels(c.stages()), 3, device),
            bias_image: Param::from_tensor(Tensor::zeros([3, c.image_size, c.image_size], device)),
            base_channels: c.base_channels,
        }
    }

    /// Starts the bias image at the logit of `mean` ([S, S, 3] in [0, 1]), clamped away from 0
    /// and 1 so the logit stays finite.
    pub fn with_mean_image(mut self, mean: &[f32], device: &Device) -> Self {
        let s = self.bias_image.dims()[1];
        let logits: Vec<f32> = mean
            .iter()
            .map(|&m| {
                let m = m.clamp(0.01, 0.99);
                (m / (1.0 - m)).ln()
            })
            .collect();
        let t = Tensor::<3>::from_data(burn::tensor::TensorData::new(logits, [s, s, 3]), device).permute([2, 0, 1]);
        self.bias_image = Param::from_tensor(t);
        self
    }

    /// latents [N, d] -> images [N, 3, S, S] in [0, 1].
    pub fn forward(&self, latents: Tensor<2>) -> Tensor<4> {
        let n = latents.dims()[0];
        let mut x = gelu(self.fc.forward(latents)).reshape([n, self.base_channels, 4, 4]);
        for conv in &self.convs {
            x = interpolate(
                x,
                InterpolateOptions::new(InterpolateMode::Nearest).with_scale_factor([2.0, 2.0]),
            );
            x = gelu(conv.forward(x));
        }
        sigmoid(self.out.forward(x) + self.bias_image.val().unsqueeze_dim::<4>(0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_follow_the_image_size() {
        let device = Device::flex();
        for size in [16, 64] {
            let c = DecoderConfig::new(24, size).unwrap();
            let d = ConvDecoder::new(&c, &device);
            let y = d.forward(Tensor::zeros([2, 24], &device));
            assert_eq!(y.dims(), [2, 3, size, size]);
        }
        assert!(DecoderConfig::new(24, 48).is_err());
        assert!(DecoderConfig::new(24, 2).is_err());
    }
}
