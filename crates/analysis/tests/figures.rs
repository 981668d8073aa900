//! Every figure function writes a PNG of its size that decodes and has marks in its plot area,
//! and refuses bad input with an error naming the problem (no panic, no file).

use std::path::Path;

use fastlewm_analysis::tradeoff::{Point, Series, write_tradeoff};
use fastlewm_analysis::{
    Curve, LearningPoint, LearningSeries, Reference, fit_line, write_chart, write_learning_curve, write_loss_curve,
};

const HEADER: &str = "step,epoch,split,loss,pred_loss,sigreg,lr,grad_norm,samples_per_s";

/// The PNG at `path` decoded: width, height and RGB pixels.
fn decode(path: &Path) -> (usize, usize, Vec<u8>) {
    fastlewm_analysis::canvas::read_png(path).unwrap()
}

/// Pixels in the box (x0..x1, y0..y1) that are neither white nor grey: coloured marks.
fn coloured(w: usize, px: &[u8], (x0, x1): (usize, usize), (y0, y1): (usize, usize)) -> usize {
    (y0..y1)
        .flat_map(|y| (x0..x1).map(move |x| (y * w + x) * 3))
        .filter(|&i| {
            let p = &px[i..i + 3];
            p.iter().max().unwrap() - p.iter().min().unwrap() > 60
        })
        .count()
}

fn metrics(steps: u64) -> String {
    let mut text = format!("{HEADER}\n");
    for step in 1..=steps {
        let pred = 0.3 / step as f64;
        text += &format!("{step},0,train,{},{pred},0.5,1e-3,1.0,100.0\n", pred + 0.05);
        if step % 10 == 0 {
            text += &format!("{step},0,val,{},{},0.6,,,\n", pred + 0.06, pred * 1.1);
        }
    }
    text
}

#[test]
fn the_loss_curve_draws_train_and_validation() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("loss.png");
    write_loss_curve(&path, &metrics(60), "two-room fast-lewm full").unwrap();
    let (w, h, px) = decode(&path);
    assert_eq!((w, h), (1200, 900));
    // The top panel (total loss) and both lower panels have coloured lines in them.
    assert!(coloured(w, &px, (150, 1150), (80, 480)) > 500);
    assert!(coloured(w, &px, (150, 580), (560, 820)) > 200);
    assert!(coloured(w, &px, (750, 1150), (560, 820)) > 200);
    // One row is enough to draw.
    write_loss_curve(&path, &format!("{HEADER}\n1,0,train,0.3,0.2,0.7,0e0,8.6,14.4\n"), "one").unwrap();
}

#[test]
fn the_loss_curve_refuses_bad_metrics() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("loss.png");
    for (text, want) in [
        ("", "empty"),
        ("a,b,c\n1,2,3\n", "no column 'step'"),
        (&format!("{HEADER}\n")[..], "no rows"),
        (&format!("{HEADER}\n3,0,train,nan,0.2,0.7,0,1,1\n")[..], "loss is NaN"),
        (
            &format!("{HEADER}\n3,0,val,0.3,0.2,,,,\n")[..],
            "sigreg '' is not a number",
        ),
    ] {
        let e = write_loss_curve(&path, text, "t").unwrap_err();
        assert!(e.contains(want) && e.contains("loss.png"), "{e:?} lacks {want:?}");
        assert!(!path.exists());
    }
}

fn point(step: u64, k: u32, val_loss: Option<f64>) -> LearningPoint {
    let p = k as f64 / 50.0;
    LearningPoint {
        step,
        success: p,
        low: (p - 0.1).max(0.0),
        high: (p + 0.1).min(1.0),
        val_loss,
    }
}

#[test]
fn the_learning_curve_draws_success_and_validation_loss() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("learning.png");
    let series = [
        LearningSeries {
            label: "lewm".into(),
            points: vec![
                point(1000, 30, Some(0.05)),
                point(250, 5, Some(0.2)),
                point(500, 12, Some(0.1)),
            ],
        },
        LearningSeries {
            label: "fast-lewm".into(),
            points: vec![point(250, 8, None), point(500, 20, None), point(1000, 40, None)],
        },
    ];
    let refs = [Reference {
        label: "do nothing".into(),
        success: 0.1,
    }];
    write_learning_curve(&path, "two-room", &series, &refs).unwrap();
    let (w, h, px) = decode(&path);
    assert_eq!((w, h), (1200, 900));
    assert!(coloured(w, &px, (150, 1150), (100, 520)) > 500, "success panel");
    assert!(coloured(w, &px, (150, 1150), (600, 820)) > 200, "validation-loss panel");
    // No validation loss anywhere: the lower panel says so instead.
    let none: Vec<LearningSeries> = vec![series[1].clone()];
    write_learning_curve(&path, "two-room", &none, &[]).unwrap();
    let (w, _, px) = decode(&path);
    assert!(coloured(w, &px, (150, 1150), (600, 820)) == 0);
}

#[test]
fn the_learning_curve_refuses_bad_points() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("learning.png");
    let one = |p: LearningPoint| {
        vec![LearningSeries {
            label: "lewm".into(),
            points: vec![p],
        }]
    };
    let cases = [
        (Vec::new(), "no learning-curve points"),
        (
            one(LearningPoint {
                success: f64::NAN,
                ..point(100, 5, None)
            }),
            "lewm at step 100",
        ),
        (
            one(LearningPoint {
                low: 0.5,
                ..point(100, 5, None)
            }),
            "outside its interval",
        ),
        (one(point(100, 5, Some(f64::INFINITY))), "validation loss is inf"),
    ];
    for (series, want) in cases {
        let e = write_learning_curve(&path, "t", &series, &[]).unwrap_err();
        assert!(e.contains(want), "{e:?} lacks {want:?}");
        assert!(!path.exists());
    }
    let bad_ref = [Reference {
        label: "random".into(),
        success: 1.5,
    }];
    let e = write_learning_curve(&path, "t", &one(point(100, 5, None)), &bad_ref).unwrap_err();
    assert!(e.contains("reference 'random'"), "{e}");
}

#[test]
fn the_open_loop_and_trade_off_charts_are_paper_sized() {
    let tmp = tempfile::tempdir().unwrap();
    let t: Vec<usize> = (1..=10).map(|k| 5 * k).collect();
    let mean: Vec<f64> = t.iter().map(|t| 0.01 * *t as f64).collect();
    let x: Vec<f64> = t.iter().map(|t| *t as f64).collect();
    let curve = Curve {
        label: "lewm".into(),
        fit: fit_line(&x, &mean),
        std: mean.iter().map(|m| m * 0.2).collect(),
        t,
        mean,
        starts: 12,
    };
    write_chart(&tmp.path().join("openloop"), &[curve], "open-loop").unwrap();
    let (w, h, px) = decode(&tmp.path().join("openloop.png"));
    assert_eq!((w, h), (1200, 750));
    assert!(coloured(w, &px, (150, 1150), (60, 650)) > 500);
    let svg = std::fs::read_to_string(tmp.path().join("openloop.svg")).unwrap();
    assert!(svg.contains("lewm (slope") && svg.contains("font-family=\"sans-serif\""));

    let series = [Series {
        label: "cem".into(),
        points: vec![
            Point {
                seconds: 0.2,
                success: 0.4,
                low: 0.3,
                high: 0.5,
            },
            Point {
                seconds: 0.9,
                success: 0.7,
                low: 0.6,
                high: 0.8,
            },
        ],
    }];
    let path = tmp.path().join("tradeoff.png");
    write_tradeoff(&path, &series, "trade-off").unwrap();
    let (w, h, px) = decode(&path);
    assert_eq!((w, h), (1200, 750));
    assert!(coloured(w, &px, (150, 1150), (60, 650)) > 300);
    // Nothing to draw is still a chart (empty axes), not a panic.
    write_tradeoff(&path, &[], "empty").unwrap();
}
