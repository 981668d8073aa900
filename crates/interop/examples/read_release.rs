//! WIP check: the three checkpoint files of a release fixture directory hold the same tensors.
//! `cargo run --release -p fastlewm-interop --example read_release -- DIR`
use fastlewm_interop::lewm_checkpoint::read_lewm_weights;

fn main() {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).expect("DIR"));
    if std::env::args().nth(2).as_deref() == Some("parity") {
        return parity(&dir);
    }
    let plain = read_lewm_weights(&dir.join("weights.pt")).unwrap();
    if let Some(preset) = std::env::args().nth(2) {
        let c = fastlewm_model::ModelConfig::preset(&preset, fastlewm_model::ModelKind::FastLewm, 2).unwrap();
        match fastlewm_interop::lewm_to_ours(&plain, &c, &dir.join("weights.pt")) {
            Ok(ours) => println!("mapped onto our {preset} config: {} tensors", ours.len()),
            Err(e) => println!("{e}"),
        }
    }
    for name in ["Fast-lewm_object.ckpt", "Fast-lewm_weights.ckpt"] {
        let got = read_lewm_weights(&dir.join(name)).unwrap_or_else(|e| panic!("{e}"));
        let missing: Vec<_> = plain.keys().filter(|k| !got.contains_key(*k)).collect();
        let extra: Vec<_> = got.keys().filter(|k| !plain.contains_key(*k)).collect();
        let differ: Vec<_> = plain
            .iter()
            .filter(|(k, v)| {
                got.get(*k)
                    .is_some_and(|g| g.shape != v.shape || g.as_f32() != v.as_f32())
            })
            .map(|(k, _)| k)
            .collect();
        println!(
            "{name}: {} tensors (plain {}); missing {missing:?}; extra {extra:?}; differing {differ:?}",
            got.len(),
            plain.len()
        );
    }
}

/// WIP parity: with DIR's `config.json` `model` (our ModelConfig), the release weights loaded
/// into burn give DIR's latents and predictions. `read_release DIR parity`
pub fn parity(dir: &std::path::Path) {
    use burn::prelude::*;
    use fastlewm_data::npy::NpyArray;
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("config.json")).unwrap()).unwrap();
    let c: fastlewm_model::ModelConfig = serde_json::from_value(cfg["model"].clone()).unwrap();
    let plain = read_lewm_weights(&dir.join("Fast-lewm_object.ckpt")).unwrap();
    let ours = fastlewm_interop::lewm_to_ours(&plain, &c, dir).unwrap();
    let tmp = std::env::temp_dir().join("release_parity.safetensors");
    fastlewm_interop::tensors::write_safetensors(&tmp, &ours).unwrap();
    let device = Device::flex();
    let model = fastlewm_model::WorldModel::load(&c, &tmp, &device).unwrap();
    let frames = NpyArray::open(&dir.join("frames.npy")).unwrap();
    let s = c.encoder.image_size;
    let f = fastlewm_model::frames_tensor(frames.as_u8().to_vec(), [4, s, s, 3], &device);
    let z = model.encode(f).unwrap();
    let zv: Vec<f32> = z.clone().into_data().try_into_vec::<f32>().unwrap();
    let want = NpyArray::open(&dir.join("latents.npy")).unwrap();
    let diff = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
    println!("latents max abs diff {:e}", diff(&zv, want.as_f32()));
    let blocks = NpyArray::open(&dir.join("blocks.npy")).unwrap();
    let (d, bd) = (c.latent_dim, c.action_block_dim());
    let a = Tensor::<3>::from_data(
        burn::tensor::TensorData::new(blocks.as_f32().to_vec(), [8, 5, bd]),
        &device,
    );
    let z0 = Tensor::<2>::from_data(
        burn::tensor::TensorData::new(want.as_f32()[..d].to_vec(), [1, d]),
        &device,
    )
    .expand([8, d]);
    let p: Vec<f32> = model.predict(z0, a).unwrap().into_data().try_into_vec::<f32>().unwrap();
    let wp = NpyArray::open(&dir.join("predictions.npy")).unwrap();
    println!("predictions max abs diff {:e}", diff(&p, wp.as_f32()));
}
