//! WIP check: the three checkpoint files of a release fixture directory hold the same tensors.
//! `cargo run --release -p fastlewm-interop --example read_release -- DIR`
use fastlewm_interop::lewm_checkpoint::read_lewm_weights;

fn main() {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).expect("DIR"));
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
