//! Image strips: one row per source (ground truth, each model's decoded reconstruction and
//! decoded open-loop prediction), one column per horizon, labelled in the embedded TTF font
//! (anti-aliased, fastlewm-analysis's canvas), as a PNG canvas.

use fastlewm_analysis::canvas::{Canvas, fit_text};

/// One labelled row; `None` leaves a cell blank (a model without an output at that horizon).
pub struct StripRow {
    pub label: String,
    pub frames: Vec<Option<Vec<u8>>>,
}

const LABEL_W: usize = 210;
const HEADER_H: usize = 48;
const GAP: usize = 4;
/// Text heights in px: the title, and the column and row labels.
const TITLE: f64 = 18.0;
const LABEL: f64 = 15.0;

/// Lays out `rows` under `columns` headers (e.g. "t=5"); every frame is `size` px square and
/// drawn `scale` times larger.
pub fn render_strips(title: &str, columns: &[String], rows: &[StripRow], size: usize, scale: usize) -> Canvas {
    let cell = size * scale + GAP;
    let w = LABEL_W + columns.len() * cell + GAP;
    let h = HEADER_H + rows.len() * cell + GAP;
    let mut cv = Canvas::new(w, h);
    let black = [0, 0, 0];
    cv.text(
        &fit_text(title, TITLE, (w - 2 * GAP) as f64),
        GAP as f64,
        4.0,
        TITLE,
        black,
    );
    for (j, c) in columns.iter().enumerate() {
        let x = LABEL_W + j * cell + cell / 2;
        cv.text_mid(&fit_text(c, LABEL, (cell - GAP) as f64), x as f64, 28.0, LABEL, black);
    }
    for (i, row) in rows.iter().enumerate() {
        let y = HEADER_H + i * cell;
        let label = fit_text(&row.label, LABEL, (LABEL_W - 3 * GAP) as f64);
        cv.text(&label, GAP as f64, (y + cell / 2) as f64 - LABEL / 2.0, LABEL, black);
        for (j, f) in row.frames.iter().enumerate().take(columns.len()) {
            let x = LABEL_W + j * cell;
            match f {
                Some(img) => cv.paste(img, size, size, x, y, scale),
                None => {
                    let grey = [200, 200, 200];
                    cv.line(
                        (x as f64, y as f64),
                        ((x + cell - GAP) as f64, (y + cell - GAP) as f64),
                        grey,
                        1,
                        None,
                    );
                }
            }
        }
    }
    cv
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_land_where_the_layout_says() {
        let red = [255, 0, 0].repeat(4 * 4);
        let rows = vec![
            StripRow {
                label: "truth".into(),
                frames: vec![Some(red.clone()), None],
            },
            StripRow {
                label: "model".into(),
                frames: vec![None, Some(red)],
            },
        ];
        let cv = render_strips("t", &["a".into(), "b".into()], &rows, 4, 2);
        let cell = 4 * 2 + GAP;
        assert_eq!(cv.w, LABEL_W + 2 * cell + GAP);
        let at = |x: usize, y: usize| cv.px[(y * cv.w + x) * 3..][..3].to_vec();
        assert_eq!(at(LABEL_W + 1, HEADER_H + 1), vec![255, 0, 0]);
        assert_eq!(at(LABEL_W + cell + 3, HEADER_H + cell + 3), vec![255, 0, 0]);
        assert_ne!(at(LABEL_W + cell + 5, HEADER_H + 5), vec![255, 0, 0]);
    }
}
