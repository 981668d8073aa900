//! Episode videos: an evaluation episode's observations as an animated GIF, the observation on
//! the left and the goal frame on the right (both scaled up by a whole factor to at least
//! 192 px), a caption under each ("step k", "goal") in the embedded font, and on the last frame
//! the verdict ("success" / "failure") with a green or red border, held for two seconds. 10
//! frames a second, looping forever. One global palette: white, black and the two border
//! colours exactly, and 252 colours fitted to the frames by NeuQuant (color_quant).

use std::borrow::Cow;
use std::collections::HashMap;
use std::path::Path;

use crate::canvas::Canvas;

/// Border colour of a successful episode's last frame.
pub const SUCCESS: [u8; 3] = [26, 150, 65];
/// Border colour of a failed episode's last frame.
pub const FAILURE: [u8; 3] = [215, 25, 28];
const WHITE: [u8; 3] = [255, 255, 255];
const BLACK: [u8; 3] = [0, 0, 0];
/// The palette's exact entries, first.
const FIXED: [[u8; 3]; 4] = [WHITE, BLACK, SUCCESS, FAILURE];

/// Frames are shown at least this many px wide.
const MIN_SHOWN: usize = 192;
/// Border width, gap between the two images, caption bar and title bar heights, in px.
const BORDER: usize = 8;
const GAP: usize = 10;
const CAPTION: usize = 34;
const TITLE: usize = 30;
const TEXT: f64 = 19.0;
/// Frame delay and the last frame's, in hundredths of a second.
const DELAY: u16 = 10;
const HOLD: u16 = 200;

/// The RGB frames of one episode and its goal, written as an animated GIF by
/// [`EpisodeVideo::write`].
pub struct EpisodeVideo {
    size: usize,
    goal: Vec<u8>,
    frames: Vec<(usize, Vec<u8>)>,
    title: String,
}

impl EpisodeVideo {
    /// A video of `size` x `size` frames with `goal` (RGB, HWC uint8: `size * size * 3` bytes)
    /// beside them.
    pub fn new(size: usize, goal: &[u8]) -> Result<EpisodeVideo, String> {
        if size == 0 || goal.len() != size * size * 3 {
            return Err(format!(
                "episode video: the goal has {} bytes, not {size}x{size} RGB",
                goal.len()
            ));
        }
        Ok(EpisodeVideo {
            size,
            goal: goal.to_vec(),
            frames: Vec::new(),
            title: String::new(),
        })
    }

    /// A title bar above the images (e.g. "two-room fast-lewm, episode 3").
    pub fn with_title(mut self, title: impl Into<String>) -> EpisodeVideo {
        self.title = title.into();
        self
    }

    /// Appends the observation after `step` env steps (RGB, HWC uint8, `size * size * 3` bytes).
    pub fn push(&mut self, step: usize, frame: &[u8]) -> Result<(), String> {
        let n = self.size * self.size * 3;
        if frame.len() != n {
            return Err(format!(
                "episode video: frame at step {step} has {} bytes, not {n}",
                frame.len()
            ));
        }
        self.frames.push((step, frame.to_vec()));
        Ok(())
    }

    /// Frames pushed so far.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The whole factor frames are scaled up by.
    fn scale(&self) -> usize {
        MIN_SHOWN.div_ceil(self.size).max(1)
    }

    /// The GIF's width and height in px.
    pub fn dimensions(&self) -> (usize, usize) {
        let cell = self.size * self.scale();
        let title = if self.title.is_empty() { 0 } else { TITLE };
        (2 * BORDER + 2 * cell + GAP, 2 * BORDER + title + cell + CAPTION)
    }

    /// Frame `i` drawn in full; the last one carries the verdict and its border.
    fn compose(&self, i: usize, success: bool) -> Canvas {
        let (w, h) = self.dimensions();
        let (scale, cell) = (self.scale(), self.size * self.scale());
        let last = i + 1 == self.frames.len();
        let mut cv = Canvas::new(w, h);
        let verdict = if success { SUCCESS } else { FAILURE };
        if last {
            for y in 0..h {
                for x in 0..w {
                    if x < BORDER || y < BORDER || x >= w - BORDER || y >= h - BORDER {
                        cv.dot(x as i64, y as i64, verdict);
                    }
                }
            }
        }
        let mut top = BORDER;
        if !self.title.is_empty() {
            let title = crate::canvas::fit_text(&self.title, TEXT, (w - 2 * BORDER) as f64);
            cv.text_mid(&title, w as f64 / 2.0, (top + 5) as f64, TEXT, BLACK);
            top += TITLE;
        }
        let (step, frame) = &self.frames[i];
        let (left, right) = (BORDER, BORDER + cell + GAP);
        cv.paste(frame, self.size, self.size, left, top, scale);
        cv.paste(&self.goal, self.size, self.size, right, top, scale);
        let cap = (top + cell + 7) as f64;
        let mid = |x: usize| (x + cell / 2) as f64;
        if last {
            cv.text_mid(&format!("step {step}:"), mid(left) - 45.0, cap, TEXT, BLACK);
            cv.text(
                if success { "success" } else { "failure" },
                mid(left) + 5.0,
                cap,
                TEXT,
                verdict,
            );
        } else {
            cv.text_mid(&format!("step {step}"), mid(left), cap, TEXT, BLACK);
        }
        cv.text_mid("goal", mid(right), cap, TEXT, BLACK);
        cv
    }

    /// The global palette: [`FIXED`] then NeuQuant's colours fitted to a sample of the frames.
    fn palette(&self, success: bool) -> (Vec<[u8; 3]>, color_quant::NeuQuant) {
        let n = self.frames.len();
        let every = n.div_ceil(16).max(1);
        let mut rgba = Vec::new();
        for i in (0..n).step_by(every).chain([n - 1]) {
            for p in self.compose(i, success).px.chunks_exact(3) {
                rgba.extend_from_slice(&[p[0], p[1], p[2], 255]);
            }
        }
        let nq = color_quant::NeuQuant::new(10, 256 - FIXED.len(), &rgba);
        let mut colours = FIXED.to_vec();
        colours.extend(nq.color_map_rgb().chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        (colours, nq)
    }

    /// Writes the animated GIF to `path`, whole or not at all (staged beside it and renamed,
    /// fastlewm-files); `success` picks the last frame's verdict and border colour.
    pub fn write(&self, path: &Path, success: bool) -> Result<(), String> {
        let fail = |e: String| format!("{}: {e}", path.display());
        if self.frames.is_empty() {
            return Err(fail("episode video: no frames".into()));
        }
        let (w, h) = self.dimensions();
        let (w16, h16) = match (u16::try_from(w), u16::try_from(h)) {
            (Ok(a), Ok(b)) => (a, b),
            _ => return Err(fail(format!("episode video: {w}x{h} px is too large for a GIF"))),
        };
        let (colours, nq) = self.palette(success);
        let flat: Vec<u8> = colours.iter().flatten().copied().collect();
        fastlewm_files::write_with(path, |out| {
            let io = std::io::Error::other;
            let mut enc = gif::Encoder::new(&mut *out, w16, h16, &flat).map_err(io)?;
            enc.set_repeat(gif::Repeat::Infinite).map_err(io)?;
            // Renders hold few distinct colours: each is looked up once.
            let mut known: HashMap<[u8; 3], u8> = HashMap::new();
            for i in 0..self.frames.len() {
                let cv = self.compose(i, success);
                let index: Vec<u8> = cv
                    .px
                    .chunks_exact(3)
                    .map(|p| {
                        let p = [p[0], p[1], p[2]];
                        *known
                            .entry(p)
                            .or_insert_with(|| match FIXED.iter().position(|c| *c == p) {
                                Some(k) => k as u8,
                                None => (FIXED.len() + nq.index_of(&[p[0], p[1], p[2], 255])) as u8,
                            })
                    })
                    .collect();
                let frame = gif::Frame {
                    width: w16,
                    height: h16,
                    delay: if i + 1 == self.frames.len() { HOLD } else { DELAY },
                    buffer: Cow::Owned(index),
                    ..gif::Frame::default()
                };
                enc.write_frame(&frame).map_err(io)?;
            }
            Ok(())
        })
        .map_err(|e| fail(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `size` x `size` frame of one colour with a white square at `at`.
    fn frame(size: usize, c: [u8; 3], at: usize) -> Vec<u8> {
        let mut f = c.repeat(size * size);
        for y in at..(at + 4).min(size) {
            for x in at..(at + 4).min(size) {
                f[(y * size + x) * 3..][..3].copy_from_slice(&[255, 255, 255]);
            }
        }
        f
    }

    /// The GIF's frames as RGBA, with its width and height.
    fn decode(path: &Path) -> (usize, usize, Vec<Vec<u8>>) {
        let mut opts = gif::DecodeOptions::new();
        opts.set_color_output(gif::ColorOutput::RGBA);
        let mut d = opts.read_info(std::fs::File::open(path).unwrap()).unwrap();
        let (w, h) = (d.width() as usize, d.height() as usize);
        let mut frames = Vec::new();
        while let Some(f) = d.read_next_frame().unwrap() {
            assert_eq!((f.width as usize, f.height as usize), (w, h));
            frames.push(f.buffer.to_vec());
        }
        (w, h, frames)
    }

    #[test]
    fn writes_the_frames_side_by_side_with_the_verdict_border() {
        let tmp = tempfile::tempdir().unwrap();
        let size = 64;
        let goal = frame(size, [40, 90, 200], 30);
        for success in [true, false] {
            let mut v = EpisodeVideo::new(size, &goal)
                .unwrap()
                .with_title("two-room, episode 0");
            for k in 0..3 {
                v.push(5 * k, &frame(size, [200, 180, 60], 10 * k)).unwrap();
            }
            let path = tmp.path().join(format!("ep-{success}.gif"));
            v.write(&path, success).unwrap();
            let (w, h, frames) = decode(&path);
            assert_eq!((w, h), v.dimensions());
            assert!(w >= 2 * 192 && h >= 192, "{w}x{h}");
            assert_eq!(frames.len(), 3);
            let at = |f: &[u8], x: usize, y: usize| f[(y * w + x) * 4..][..3].to_vec();
            let want = if success { SUCCESS } else { FAILURE };
            let last = frames.last().unwrap();
            assert_eq!(at(last, 2, 2), want.to_vec());
            assert_eq!(at(last, w - 3, h - 3), want.to_vec());
            assert_eq!(at(&frames[0], 2, 2), WHITE.to_vec(), "only the last frame has a border");
            // The observation (left) and the goal (right), scaled 3x, keep their colours closely.
            let close = |a: Vec<u8>, b: [u8; 3]| a.iter().zip(b).all(|(x, y)| (*x as i32 - y as i32).abs() <= 12);
            let top = BORDER + TITLE;
            assert!(close(at(&frames[0], BORDER + 150, top + 150), [200, 180, 60]));
            assert!(close(at(&frames[0], BORDER + 192 + GAP + 10, top + 10), [40, 90, 200]));
            // Caption text is drawn below the images.
            let caption = (top + 192..h - BORDER).flat_map(|y| (BORDER..w - BORDER).map(move |x| (x, y)));
            assert!(caption.filter(|&(x, y)| at(&frames[0], x, y)[0] < 100).count() > 30);
            let names = std::fs::read_dir(tmp.path()).unwrap().count();
            assert_eq!(names, if success { 1 } else { 2 }, "no staging file is left");
        }
    }

    #[test]
    fn a_300_frame_episode_writes_in_a_few_seconds() {
        let tmp = tempfile::tempdir().unwrap();
        let mut v = EpisodeVideo::new(64, &frame(64, [40, 90, 200], 30)).unwrap();
        for k in 0..300 {
            v.push(k, &frame(64, [200, 180, 60], k % 60)).unwrap();
        }
        let t = std::time::Instant::now();
        v.write(&tmp.path().join("long.gif"), false).unwrap();
        let s = t.elapsed().as_secs_f64();
        assert!(s < 10.0, "300 frames took {s:.1} s (2 s on a 2-core Xeon)");
        assert_eq!(decode(&tmp.path().join("long.gif")).2.len(), 300);
    }

    #[test]
    fn bad_frames_are_refused() {
        assert!(EpisodeVideo::new(8, &[0; 10]).is_err());
        let mut v = EpisodeVideo::new(8, &[0; 8 * 8 * 3]).unwrap();
        assert!(v.push(0, &[0; 5]).unwrap_err().contains("step 0"));
        let tmp = tempfile::tempdir().unwrap();
        assert!(
            v.write(&tmp.path().join("x.gif"), true)
                .unwrap_err()
                .contains("no frames")
        );
    }
}
