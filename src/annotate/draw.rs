//! Drawing on a packed RGB frame: thick lines, boxes, dots and captions in
//! an 8x8 bitmap font (font8x8), clipped to the frame. Pure.

use crate::perception::pose::{Person, kp};

pub type Rgb = [u8; 3];

#[derive(Debug)]
pub struct Canvas<'a> {
    pub rgb: &'a mut [u8],
    pub width: u32,
    pub height: u32,
}

/// The COCO skeleton's bones.
pub const BONES: [(usize, usize); 16] = [
    (kp::LEFT_EAR, kp::LEFT_EYE),
    (kp::LEFT_EYE, kp::NOSE),
    (kp::NOSE, kp::RIGHT_EYE),
    (kp::RIGHT_EYE, kp::RIGHT_EAR),
    (kp::LEFT_SHOULDER, kp::RIGHT_SHOULDER),
    (kp::LEFT_SHOULDER, kp::LEFT_ELBOW),
    (kp::LEFT_ELBOW, kp::LEFT_WRIST),
    (kp::RIGHT_SHOULDER, kp::RIGHT_ELBOW),
    (kp::RIGHT_ELBOW, kp::RIGHT_WRIST),
    (kp::LEFT_SHOULDER, kp::LEFT_HIP),
    (kp::RIGHT_SHOULDER, kp::RIGHT_HIP),
    (kp::LEFT_HIP, kp::RIGHT_HIP),
    (kp::LEFT_HIP, kp::LEFT_KNEE),
    (kp::LEFT_KNEE, kp::LEFT_ANKLE),
    (kp::RIGHT_HIP, kp::RIGHT_KNEE),
    (kp::RIGHT_KNEE, kp::RIGHT_ANKLE),
];

impl Canvas<'_> {
    fn put(&mut self, x: i64, y: i64, c: Rgb) {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return;
        }
        let i = (y as usize * self.width as usize + x as usize) * 3;
        self.rgb[i..i + 3].copy_from_slice(&c);
    }

    /// The floor as the person-down rule knows it: a short line under each
    /// footprint, a fifth of the standing height wide, in a frame taken
    /// with the camera at `camera`.
    pub fn floor(
        &mut self,
        floor: &crate::perception::down::Floor,
        camera: Option<[f64; 2]>,
        fov: (f64, f64),
        thick: i64,
        c: Rgb,
    ) {
        let frame = (self.width, self.height);
        for p in floor.footprints() {
            let at = |x: f32| crate::perception::down::in_picture((x, p.y), frame, camera, fov);
            let half = 0.1 * p.height;
            self.line(at(p.x - half), at(p.x + half), thick, c);
        }
    }

    /// A filled square of side `2r + 1` around a point.
    pub fn dot(&mut self, (x, y): (f32, f32), r: i64, c: Rgb) {
        let (w, h) = (self.width as f32, self.height as f32);
        if !(x.is_finite() && y.is_finite()) || x < -w || y < -h || x > 2.0 * w || y > 2.0 * h {
            return;
        }
        let (x, y) = (x.round() as i64, y.round() as i64);
        for dy in -r..=r {
            for dx in -r..=r {
                self.put(x + dx, y + dy, c);
            }
        }
    }

    /// A line `thick` pixels wide (a dot stamped along it), clipped to
    /// the frame first, however far off it a detector put a point.
    pub fn line(&mut self, a: (f32, f32), b: (f32, f32), thick: i64, c: Rgb) {
        let m = thick as f32;
        let bounds = (-m, -m, self.width as f32 + m, self.height as f32 + m);
        let Some((a, b)) = clip(a, b, bounds) else {
            return;
        };
        let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
        let steps = len.ceil() as usize;
        let r = (thick - 1) / 2;
        for i in 0..=steps {
            let f = if steps == 0 {
                0.0
            } else {
                i as f32 / steps as f32
            };
            self.dot((a.0 + (b.0 - a.0) * f, a.1 + (b.1 - a.1) * f), r, c);
        }
    }

    pub fn rect(&mut self, b: [f32; 4], thick: i64, c: Rgb) {
        let [x1, y1, x2, y2] = b;
        self.line((x1, y1), (x2, y1), thick, c);
        self.line((x2, y1), (x2, y2), thick, c);
        self.line((x2, y2), (x1, y2), thick, c);
        self.line((x1, y2), (x1, y1), thick, c);
    }

    /// A person's box, bones and joints; keypoints below `min_conf` are
    /// left out, as the rules leave them out.
    pub fn person(&mut self, p: &Person, min_conf: f32, thick: i64, c: Rgb) {
        self.rect(p.bbox, thick, c);
        for (a, b) in BONES {
            if let (Some(a), Some(b)) = (p.point(a, min_conf), p.point(b, min_conf)) {
                self.line(a, b, thick, c);
            }
        }
        for i in 0..kp::COUNT {
            if let Some(pt) = p.point(i, min_conf) {
                self.dot(pt, thick, c);
            }
        }
    }

    /// A caption at (`x`, `y`), `scale` pixels per font pixel, on a dark
    /// band so it reads over any picture. Characters outside ASCII are
    /// drawn as `?`. Returns the caption's height.
    pub fn text(&mut self, x: i64, y: i64, scale: i64, s: &str, c: Rgb) -> i64 {
        let (cw, ch) = (8 * scale, 8 * scale);
        let pad = scale;
        let n = s.chars().count() as i64;
        for yy in y..y + ch + 2 * pad {
            for xx in x..x + n * cw + 2 * pad {
                self.put(xx, yy, [16, 16, 16]);
            }
        }
        for (i, chr) in s.chars().enumerate() {
            let glyph = font8x8::legacy::BASIC_LEGACY
                .get(chr as usize)
                .unwrap_or(&font8x8::legacy::BASIC_LEGACY[b'?' as usize]);
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits & (1 << col) != 0 {
                        for sy in 0..scale {
                            for sx in 0..scale {
                                self.put(
                                    x + pad + i as i64 * cw + col * scale + sx,
                                    y + pad + row as i64 * scale + sy,
                                    c,
                                );
                            }
                        }
                    }
                }
            }
        }
        ch + 2 * pad
    }
}

/// The part of the segment `a`-`b` inside `(x0, y0, x1, y1)`
/// (Liang-Barsky); `None` when none is, or a point is not a number.
fn clip(
    a: (f32, f32),
    b: (f32, f32),
    (x0, y0, x1, y1): (f32, f32, f32, f32),
) -> Option<((f32, f32), (f32, f32))> {
    if ![a.0, a.1, b.0, b.1].iter().all(|v| v.is_finite()) {
        return None;
    }
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut lo, mut hi) = (0.0f32, 1.0f32);
    for (p, q) in [
        (-dx, a.0 - x0),
        (dx, x1 - a.0),
        (-dy, a.1 - y0),
        (dy, y1 - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                lo = lo.max(r);
            } else {
                hi = hi.min(r);
            }
        }
    }
    (lo <= hi).then_some((
        (a.0 + lo * dx, a.1 + lo * dy),
        (a.0 + hi * dx, a.1 + hi * dy),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn canvas(buf: &mut Vec<u8>) -> Canvas<'_> {
        Canvas {
            rgb: buf,
            width: 40,
            height: 20,
        }
    }

    fn at(buf: &[u8], x: usize, y: usize) -> Rgb {
        let i = (y * 40 + x) * 3;
        [buf[i], buf[i + 1], buf[i + 2]]
    }

    const RED: Rgb = [255, 0, 0];

    #[test]
    fn a_line_covers_its_ends_and_its_middle_only() {
        let mut buf = vec![0; 40 * 20 * 3];
        canvas(&mut buf).line((2.0, 2.0), (30.0, 16.0), 1, RED);
        for (x, y) in [(2, 2), (16, 9), (30, 16)] {
            assert_eq!(at(&buf, x, y), RED, "({x}, {y})");
        }
        assert_eq!(at(&buf, 30, 2), [0, 0, 0]);
    }

    #[test]
    fn drawing_off_the_frame_is_clipped_not_a_panic() {
        let mut buf = vec![0; 40 * 20 * 3];
        let mut c = canvas(&mut buf);
        c.line((-1e9, -5.0), (1e9, 500.0), 3, RED);
        c.line((f32::NAN, 0.0), (3.0, 3.0), 3, RED);
        c.line((1e20, 1e20), (-1e20, 1e20), 3, RED);
        c.dot((1e20, -1e20), 3, RED);
        c.dot((f32::INFINITY, 0.0), 3, RED);
        c.rect([-10.0, -10.0, 100.0, 100.0], 2, RED);
        c.text(35, 15, 2, "überlong caption", RED);
        assert_eq!(buf.len(), 40 * 20 * 3);
    }

    #[test]
    fn a_line_from_far_off_the_frame_is_drawn_solid_where_it_crosses() {
        let mut buf = vec![0; 40 * 20 * 3];
        canvas(&mut buf).line((-1e7, 10.0), (1e7, 10.0), 1, RED);
        assert!((0..40).all(|x| at(&buf, x, 10) == RED));
    }

    #[test]
    fn text_draws_the_glyph_on_a_dark_band() {
        let mut buf = vec![200; 40 * 20 * 3];
        let h = canvas(&mut buf).text(0, 0, 1, "I", RED);
        assert_eq!(h, 10);
        // The band is dark where the glyph is not, the glyph is the colour.
        assert_eq!(at(&buf, 0, 0), [16, 16, 16]);
        let lit = (0..10)
            .flat_map(|y| (0..10).map(move |x| (x, y)))
            .filter(|&(x, y)| at(&buf, x, y) == RED)
            .count();
        assert!(lit >= 10, "{lit} pixels of the glyph");
        // Beyond the band: untouched.
        assert_eq!(at(&buf, 20, 15), [200, 200, 200]);
    }
}
