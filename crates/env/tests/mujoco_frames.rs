//! fastlewm's CPU rasteriser for MuJoCo scenes (`crates/env/src/mujoco/render/`) against
//! MuJoCo's own OpenGL renderer: stable-worldmodel's `swm/OGBCube-v0` renders camera
//! `front_pixels` at 224x224 and 64x64 (`scripts/mujoco_frames.py`, 12 states: 6 seeds, at the
//! reset and after 30 random actions); we set the same qpos, qvel, mocap poses and geom rgba
//! in the exported scene, run `mj_forward`, draw, and compare: the mean absolute difference per
//! channel, and the centroid of the cube's pixels. The measured numbers are printed.
//!
//! Needs the exported scenes (`bash scripts/mujoco-scenes`) and the project's Python with an
//! OpenGL backend for MuJoCo (EGL or OSMesa); skipped with a notice without them, a failure
//! under CI. `FASTLEWM_FRAMES_OUT=<dir>` also writes side-by-side PPMs (theirs | ours | 4x
//! difference); `FASTLEWM_FRAMES_REF=<dir>` reads the original's frames from a folder the
//! script wrote instead of running it.
#![cfg(feature = "mujoco")]

use std::path::{Path, PathBuf};
use std::time::Instant;

use fastlewm_env::RgbImage;
use fastlewm_env::mujoco::render::SceneRenderer;
use mujoco_rs::prelude::{MjData, MjModel};
use serde_json::Value;

/// Largest mean absolute difference (0..255, averaged over pixels and channels) allowed per
/// image size, and the largest cube-centroid offset in pixels. Measured (6 frames, EGL with
/// Mesa's llvmpipe): at most 0.86 at 224 px and 1.5 at 64 px, centroids within 0.33 and 0.3
/// px; the bounds leave room for another OpenGL implementation's rasterisation.
const MAX_MEAN_ABS: [(usize, f64); 2] = [(224, 1.5), (64, 2.5)];
const MAX_CENTROID_PX: [(usize, f64); 2] = [(224, 1.5), (64, 1.0)];

/// f64 values sent as their bit patterns (`bits` in mujoco_frames.py).
fn floats(v: &Value) -> Vec<f64> {
    let bits: Vec<u64> = serde_json::from_value(v.clone()).unwrap();
    bits.into_iter().map(f64::from_bits).collect()
}

/// The centroid (x, y) and count of the cube's pixels: saturated red, unlike the target
/// marker (red at alpha 0.2 over the dark floor) and the purple gripper.
fn cube_centroid(img: &RgbImage) -> Option<([f64; 2], usize)> {
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
    for y in 0..img.height {
        for x in 0..img.width {
            let [r, g, b] = img.pixel(x, y).map(f64::from);
            if r > 90.0 && r > 2.2 * g && r > 1.8 * b {
                sx += x as f64 + 0.5;
                sy += y as f64 + 0.5;
                n += 1;
            }
        }
    }
    (n > 0).then(|| ([sx / n as f64, sy / n as f64], n))
}

/// Mean |a - b| over pixels, per channel.
fn mean_abs(a: &RgbImage, b: &RgbImage) -> [f64; 3] {
    let mut s = [0.0f64; 3];
    for (i, (x, y)) in a.data.iter().zip(&b.data).enumerate() {
        s[i % 3] += (*x as f64 - *y as f64).abs();
    }
    s.map(|v| v / (a.width * a.height) as f64)
}

fn write_ppm(path: &Path, theirs: &RgbImage, ours: &RgbImage) {
    let (w, h) = (theirs.width, theirs.height);
    let mut out = format!("P6\n{} {h}\n255\n", 3 * w).into_bytes();
    for y in 0..h {
        for img in [theirs, ours] {
            out.extend_from_slice(&img.data[y * w * 3..(y + 1) * w * 3]);
        }
        for x in 0..w {
            let (a, b) = (theirs.pixel(x, y), ours.pixel(x, y));
            out.extend((0..3).map(|k| ((a[k] as i32 - b[k] as i32).abs() * 4).min(255) as u8));
        }
    }
    std::fs::write(path, out).unwrap();
}

/// The original's frames (`scripts/mujoco_frames.py` run into a temporary folder), or None
/// where the reference Python, its packages or an OpenGL backend are missing.
fn original_frames() -> Option<(PathBuf, Value, bool)> {
    if let Some(dir) = std::env::var_os("FASTLEWM_FRAMES_REF").map(PathBuf::from) {
        let meta = serde_json::from_str(&std::fs::read_to_string(dir.join("frames.json")).unwrap()).unwrap();
        return Some((dir, meta, false));
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/mujoco_frames.py");
    let check = format!(
        "import runpy, sys; sys.argv = ['x', '--probe']; import stable_worldmodel, ogbench, mujoco; \
         assert mujoco.__version__ == '3.17.0'; runpy.run_path({:?}, run_name='__main__')",
        script.display().to_string()
    );
    let py = fastlewm_testkit::reference_python(
        &check,
        "stable-worldmodel + OGBench on MuJoCo 3.17.0 with an OpenGL backend (EGL: libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri)",
    )?;
    let dir = std::env::temp_dir().join(format!("fastlewm-mujoco-frames-{}", std::process::id()));
    fastlewm_testkit::run_python(&py, &script, &[dir.as_os_str()], b"");
    let meta = serde_json::from_str(&std::fs::read_to_string(dir.join("frames.json")).unwrap()).unwrap();
    Some((dir, meta, true))
}

#[test]
fn cube_single_frames_match_mujocos_renderer() {
    let scenes = fastlewm_env::mujoco::scenes_dir();
    let model = match fastlewm_env::mujoco::load_scene(&scenes, "cube-single") {
        Ok(m) => m,
        Err(e) if fastlewm_testkit::in_ci() => panic!("{e}"),
        Err(e) => {
            eprintln!("skipped: {e}");
            return;
        }
    };
    let t = Instant::now();
    let renderer = SceneRenderer::new(&model, "front_pixels").unwrap();
    eprintln!(
        "cube-single frames: renderer built in {:.0} ms; triangles per detail level {:?}",
        t.elapsed().as_secs_f64() * 1e3,
        renderer.triangle_counts()
    );
    assert!(SceneRenderer::new(&model, "no_such_camera").is_err());
    let Some((dir, meta, made)) = original_frames() else {
        return;
    };
    eprintln!(
        "cube-single frames: original {} (MUJOCO_GL={})",
        meta["versions"], meta["gl"]
    );
    let dump = std::env::var_os("FASTLEWM_FRAMES_OUT").map(PathBuf::from);
    let mut worst = std::collections::BTreeMap::new();
    let mut timing = std::collections::BTreeMap::new();
    for (k, f) in meta["frames"].as_array().unwrap().iter().enumerate() {
        let mut m: MjModel = model.clone();
        let rgba: Vec<f64> = serde_json::from_value(f["geom_rgba"].clone()).unwrap();
        for (g, c) in m.geom_rgba_mut().iter_mut().enumerate() {
            *c = [0, 1, 2, 3].map(|j| rgba[4 * g + j] as f32);
        }
        let mut data = MjData::new(Box::new(m));
        data.qpos_mut().copy_from_slice(&floats(&f["qpos"]));
        data.qvel_mut().copy_from_slice(&floats(&f["qvel"]));
        for (dst, src) in data.mocap_pos_mut().iter_mut().zip(floats(&f["mocap_pos"]).chunks(3)) {
            dst.copy_from_slice(src);
        }
        for (dst, src) in data.mocap_quat_mut().iter_mut().zip(floats(&f["mocap_quat"]).chunks(4)) {
            dst.copy_from_slice(src);
        }
        data.forward();
        for size in [224usize, 64] {
            let raw = std::fs::read(dir.join(format!("{k}_{size}.rgb"))).unwrap();
            let theirs = RgbImage {
                width: size,
                height: size,
                data: raw,
            };
            let mut ours = RgbImage::new(size, size);
            renderer.draw(data.model(), &data, &mut ours);
            let reps = if size == 64 { 50 } else { 10 };
            let t = Instant::now();
            for _ in 0..reps {
                renderer.draw(data.model(), &data, &mut ours);
            }
            let ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
            timing.entry(size).or_insert_with(Vec::new).push(ms);
            let mae = mean_abs(&theirs, &ours);
            let (ct, co) = (cube_centroid(&theirs), cube_centroid(&ours));
            let offset = match (ct, co) {
                (Some((a, _)), Some((b, _))) => ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt(),
                (None, None) => 0.0,
                _ => f64::INFINITY,
            };
            eprintln!(
                "frame {k} (seed {}, {} steps) {size}px: mean |ours - MuJoCo| per channel {:.2?}, cube centroid theirs {:?} ours {:?} offset {offset:.2} px, {ms:.2} ms",
                f["seed"],
                f["steps"],
                mae,
                ct.map(|(c, n)| (c.map(|v| (v * 10.0).round() / 10.0), n)),
                co.map(|(c, n)| (c.map(|v| (v * 10.0).round() / 10.0), n)),
            );
            let e = worst.entry(size).or_insert((0.0f64, 0.0f64));
            e.0 = e.0.max((mae[0] + mae[1] + mae[2]) / 3.0);
            e.1 = e.1.max(offset);
            if let Some(out) = &dump {
                std::fs::create_dir_all(out).unwrap();
                write_ppm(&out.join(format!("{k}_{size}.ppm")), &theirs, &ours);
            }
        }
    }
    if made {
        std::fs::remove_dir_all(&dir).ok();
    }
    for (size, ms) in &timing {
        let mean = ms.iter().sum::<f64>() / ms.len() as f64;
        eprintln!("cube-single frames: {size}x{size} drawn in {mean:.2} ms on average");
    }
    for (size, max_mae) in MAX_MEAN_ABS {
        let (mae, offset) = worst[&size];
        let max_off = MAX_CENTROID_PX.iter().find(|(s, _)| *s == size).unwrap().1;
        eprintln!(
            "cube-single frames: {size}px worst mean abs difference {mae:.2} (bound {max_max}), worst cube offset {offset:.2} px (bound {max_off})",
            max_max = max_mae
        );
        assert!(mae <= max_mae, "{size}px: mean abs difference {mae:.2} > {max_mae}");
        assert!(
            offset <= max_off,
            "{size}px: cube centroid {offset:.2} px off > {max_off}"
        );
    }
}
