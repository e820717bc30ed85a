//! Keypoints and binary descriptors in the manner of ORB (Rublee et al.
//! 2011, as OpenCV's `ORB` and ORB-SLAM build them): FAST-9 corners on a
//! pyramid of scale 1.2, ranked by Harris' response and spread over a grid,
//! each given the angle of its patch's intensity centroid (radius 15), and
//! a steered BRIEF descriptor: 256 intensity comparisons of a Gaussian
//! (sigma 2) smoothed patch at point pairs rotated by that angle.
//!
//! The pairs are BRIEF's G II sampling (isotropic Gaussian, sigma S/5 for
//! the 31-pixel patch, clipped to 13 px), drawn once from a fixed seed: not
//! OpenCV's learned table, so the bits differ from OpenCV's, and
//! `scripts/orb_check.py` compares the two by what matters, how well each
//! matches the same keypoints between real frames.

use super::image::{separable, Gray};
use crate::geometry::Vec2;
use crate::model::appearance::Descriptor;
use std::sync::OnceLock;

/// The detector's and descriptor's settings (ORB's defaults where it has them).
#[derive(Clone, Debug, PartialEq)]
pub struct OrbOptions {
    /// Keypoints wanted over all levels. Default 1500.
    pub n_features: usize,
    /// Pyramid levels. Default 8.
    pub levels: usize,
    /// Scale between levels. Default 1.2.
    pub scale: f64,
    /// FAST's intensity threshold, grey levels. Default 20.
    pub fast_threshold: f32,
    /// Grid cell of the spread, pixels of each level. Default 32.
    pub cell: usize,
}

impl Default for OrbOptions {
    fn default() -> Self {
        OrbOptions { n_features: 1500, levels: 8, scale: 1.2, fast_threshold: 20.0, cell: 32 }
    }
}

/// A keypoint: where (level-0 pixels), on which level, its patch's angle
/// (radians, image axes) and Harris response.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keypoint {
    pub uv: Vec2,
    pub level: usize,
    pub angle: f32,
    pub response: f32,
}

/// Pixels kept clear of each level's border: the rotated pattern reaches
/// 13 sqrt 2 < 19 px and the centroid's circle 15 (ORB's edge threshold).
const EDGE: usize = 19;
const PATCH_RADIUS: i32 = 15;

/// The 16 pixels of FAST's Bresenham circle of radius 3, in order.
const CIRCLE: [(i32, i32); 16] = [
    (0, -3),
    (1, -3),
    (2, -2),
    (3, -1),
    (3, 0),
    (3, 1),
    (2, 2),
    (1, 3),
    (0, 3),
    (-1, 3),
    (-2, 2),
    (-3, 1),
    (-3, 0),
    (-3, -1),
    (-2, -2),
    (-1, -3),
];

/// A level of the pyramid: the image and its scale to level 0.
struct Level {
    img: Gray,
    scale: f64,
}

/// Detects keypoints over the pyramid of `img` and describes each.
pub fn detect_and_describe(img: &Gray, o: &OrbOptions) -> (Vec<Keypoint>, Vec<Descriptor>) {
    use rayon::prelude::*;
    let levels = pyramid(img, o);
    let quota = level_quotas(o, levels.len());
    // the levels are independent: in parallel (the same keypoints in the same order)
    let per_level: Vec<Vec<(Keypoint, Descriptor)>> = levels
        .par_iter()
        .enumerate()
        .map(|(l, lv)| {
            let smooth = smoothed(&lv.img);
            fast_keypoints(&lv.img, o.fast_threshold, quota[l], o.cell)
                .into_iter()
                .map(|(x, y, response)| {
                    let angle = centroid_angle(&lv.img, x, y);
                    let uv = Vec2::new((x as f64 + 0.5) * lv.scale - 0.5, (y as f64 + 0.5) * lv.scale - 0.5);
                    (Keypoint { uv, level: l, angle, response }, describe_at(&smooth, x, y, angle))
                })
                .collect()
        })
        .collect();
    per_level.into_iter().flatten().unzip()
}

/// Descriptors of given level-0 keypoints, each at its own angle (the
/// check against OpenCV's ORB on the same keypoints); `None` for one too
/// near the border.
pub fn describe(img: &Gray, kps: &[Keypoint]) -> Vec<Option<Descriptor>> {
    let smooth = smoothed(img);
    kps.iter()
        .map(|k| {
            let (x, y) = (k.uv.x.round() as i64, k.uv.y.round() as i64);
            let inside = x >= EDGE as i64
                && y >= EDGE as i64
                && x + (EDGE as i64) < img.w as i64
                && y + (EDGE as i64) < img.h as i64;
            inside.then(|| describe_at(&smooth, x as usize, y as usize, k.angle))
        })
        .collect()
}

/// Each level's share of the keypoints, falling with its area as ORB's
/// (`n (1 - f) / (1 - f^L) f^l`, f = 1 / scale).
fn level_quotas(o: &OrbOptions, levels: usize) -> Vec<usize> {
    let f = 1.0 / o.scale;
    let first = o.n_features as f64 * (1.0 - f) / (1.0 - f.powi(levels as i32));
    (0..levels).map(|l| (first * f.powi(l as i32)).round() as usize).collect()
}

/// The 7x7 Gaussian of sigma 2 the descriptor compares on (ORB's).
fn smoothed(img: &Gray) -> Gray {
    let k: Vec<f32> = (-3..=3).map(|i: i32| (-(i * i) as f32 / 8.0).exp()).collect();
    let s: f32 = k.iter().sum();
    separable(img, &k.iter().map(|v| v / s).collect::<Vec<_>>())
}

/// The levels, each resized (bilinear) from the one above by `scale`, down
/// to one too small to hold a patch.
fn pyramid(img: &Gray, o: &OrbOptions) -> Vec<Level> {
    let mut out: Vec<Level> = Vec::with_capacity(o.levels);
    for l in 0..o.levels.max(1) {
        let scale = o.scale.powi(l as i32);
        let (w, h) = ((img.w as f64 / scale).round() as usize, (img.h as f64 / scale).round() as usize);
        if w < 2 * EDGE + 8 || h < 2 * EDGE + 8 {
            break;
        }
        let level = match out.last() {
            None => img.clone(),
            Some(prev) => resize(&prev.img, w, h),
        };
        out.push(Level { img: level, scale });
    }
    out
}

/// `src` resampled to `w` x `h` (bilinear, pixel centers aligned).
fn resize(src: &Gray, w: usize, h: usize) -> Gray {
    let (sx, sy) = (src.w as f32 / w as f32, src.h as f32 / h as f32);
    let mut out = Gray::new(w, h);
    for y in 0..h {
        let v = (y as f32 + 0.5) * sy - 0.5;
        for x in 0..w {
            out.data[y * w + x] = src.sample((x as f32 + 0.5) * sx - 0.5, v);
        }
    }
    out
}

/// FAST-9 corners of one level, 3x3 non-maximum suppressed on FAST's
/// score and ranked by Harris' response: the `quota` strongest, each cell
/// of `cell` px keeping at most twice its share.
fn fast_keypoints(img: &Gray, t: f32, quota: usize, cell: usize) -> Vec<(usize, usize, f32)> {
    if quota == 0 {
        return Vec::new();
    }
    let (w, h) = (img.w, img.h);
    let mut score = vec![0.0f32; w * h];
    let lo = EDGE - 1;
    let offsets: [isize; 16] = CIRCLE.map(|(dx, dy)| dy as isize * w as isize + dx as isize);
    for y in lo..h - lo {
        for x in lo..w - lo {
            score[y * w + x] = fast_score(&img.data, y * w + x, &offsets, t);
        }
    }
    let mut found = Vec::new();
    for y in EDGE..h - EDGE {
        for x in EDGE..w - EDGE {
            let s = score[y * w + x];
            if s <= 0.0 {
                continue;
            }
            let peak = (-1i32..=1).all(|dy| {
                (-1i32..=1).all(|dx| {
                    (dx == 0 && dy == 0) || score[(y as i32 + dy) as usize * w + (x as i32 + dx) as usize] < s
                })
            });
            if peak {
                found.push((x, y, harris(img, x, y)));
            }
        }
    }
    // the spread: each cell keeps its strongest, twice its share at most
    let cell = cell.max(8);
    let (cw, ch) = (w.div_ceil(cell), h.div_ceil(cell));
    let per_cell = (2 * quota).div_ceil(cw * ch).max(1);
    found.sort_by(|a, b| b.2.total_cmp(&a.2));
    let mut in_cell = vec![0usize; cw * ch];
    let mut kept = Vec::with_capacity(quota);
    for &(x, y, r) in &found {
        let c = (y / cell) * cw + x / cell;
        if in_cell[c] < per_cell {
            in_cell[c] += 1;
            kept.push((x, y, r));
            if kept.len() == quota {
                break;
            }
        }
    }
    kept
}

/// FAST-9's test at pixel `i` (the circle at `offsets` from it): 9
/// contiguous circle pixels all brighter than the center by `t`, or all
/// darker; the score is the summed excess over `t` of the pixels of that
/// kind (0: not a corner).
#[inline]
fn fast_score(data: &[f32], i: usize, offsets: &[isize; 16], t: f32) -> f32 {
    let c = data[i];
    let at = |k: usize| data[(i as isize + offsets[k]) as usize];
    // an arc of 9 of the 16 holds pixel 0 or 8, and pixel 4 or 12
    let differs = |v: f32| v > c + t || v < c - t;
    if !(differs(at(0)) || differs(at(8))) || !(differs(at(4)) || differs(at(12))) {
        return 0.0;
    }
    let (mut bm, mut dm) = (0u32, 0u32);
    let (mut bs, mut ds) = (0.0f32, 0.0f32);
    for k in 0..16 {
        let v = at(k);
        if v > c + t {
            bm |= 1 << k;
            bs += v - c - t;
        } else if v < c - t {
            dm |= 1 << k;
            ds += c - t - v;
        }
    }
    let run9 = |m: u32| {
        let mut r = m | (m << 16);
        for _ in 0..8 {
            r &= r >> 1;
        }
        r != 0
    };
    match (run9(bm), run9(dm)) {
        (true, true) => bs.max(ds),
        (true, false) => bs,
        (false, true) => ds,
        _ => 0.0,
    }
}

/// Harris' response (k 0.04) of the 7x7 block of Sobel gradients at (x, y).
fn harris(img: &Gray, x: usize, y: usize) -> f32 {
    let w = img.w;
    let p = |xx: usize, yy: usize| img.data[yy * w + xx];
    let (mut a, mut b, mut c) = (0.0f32, 0.0f32, 0.0f32);
    for yy in y - 3..=y + 3 {
        for xx in x - 3..=x + 3 {
            let gx = (p(xx + 1, yy - 1) + 2.0 * p(xx + 1, yy) + p(xx + 1, yy + 1))
                - (p(xx - 1, yy - 1) + 2.0 * p(xx - 1, yy) + p(xx - 1, yy + 1));
            let gy = (p(xx - 1, yy + 1) + 2.0 * p(xx, yy + 1) + p(xx + 1, yy + 1))
                - (p(xx - 1, yy - 1) + 2.0 * p(xx, yy - 1) + p(xx + 1, yy - 1));
            a += gx * gx;
            b += gy * gy;
            c += gx * gy;
        }
    }
    a * b - c * c - 0.04 * (a + b) * (a + b)
}

/// The angle of the vector from (x, y) to its patch's intensity centroid
/// (the disc of radius 15), radians.
fn centroid_angle(img: &Gray, x: usize, y: usize) -> f32 {
    let (mut m10, mut m01) = (0.0f32, 0.0f32);
    let r2 = PATCH_RADIUS * PATCH_RADIUS;
    for v in -PATCH_RADIUS..=PATCH_RADIUS {
        let row = (y as i32 + v) as usize * img.w;
        for u in -PATCH_RADIUS..=PATCH_RADIUS {
            if u * u + v * v <= r2 {
                let i = img.data[row + (x as i32 + u) as usize];
                m10 += u as f32 * i;
                m01 += v as f32 * i;
            }
        }
    }
    m01.atan2(m10)
}

/// The 256 point pairs, (x1, y1, x2, y2) in pixels of the patch.
fn pattern() -> &'static [[i8; 4]; 256] {
    static P: OnceLock<[[i8; 4]; 256]> = OnceLock::new();
    P.get_or_init(|| {
        // splitmix64 from a fixed seed, Box-Muller normals of sigma 31 / 5
        let mut state: u64 = 0x5eed_0f0b_b1e5;
        let mut uniform = || {
            state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut normal = || {
            let (a, b) = (uniform().max(1e-300), uniform());
            (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos() * (31.0 / 5.0)
        };
        let mut p = [[0i8; 4]; 256];
        let mut i = 0;
        while i < 256 {
            let q: [i8; 4] = std::array::from_fn(|_| normal().round().clamp(-13.0, 13.0) as i8);
            if (q[0], q[1]) != (q[2], q[3]) {
                p[i] = q;
                i += 1;
            }
        }
        p
    })
}

/// The steered BRIEF descriptor at pixel (x, y) of the smoothed level: bit
/// i is set when the pair's first point (rotated by `angle`, rounded) is
/// darker than its second.
fn describe_at(smooth: &Gray, x: usize, y: usize, angle: f32) -> Descriptor {
    let (s, c) = angle.sin_cos();
    let w = smooth.w as i32;
    let at = |px: i8, py: i8| {
        let (px, py) = (px as f32, py as f32);
        let u = (px * c - py * s).round() as i32;
        let v = (px * s + py * c).round() as i32;
        smooth.data[((y as i32 + v) * w + x as i32 + u) as usize]
    };
    let mut d = [0u64; 4];
    for (i, q) in pattern().iter().enumerate() {
        if at(q[0], q[1]) < at(q[2], q[3]) {
            d[i / 64] |= 1 << (i % 64);
        }
    }
    Descriptor(d)
}

/// How frame descriptors are matched to learned ones.
#[derive(Clone, Debug, PartialEq)]
pub struct MatchRule {
    /// A match's distance at most this many bits. Default 64 (of 256).
    pub max_distance: u32,
    /// Lowe's ratio: the best point's distance under this times the next
    /// point's. Default 0.8.
    pub ratio: f32,
}

impl Default for MatchRule {
    fn default() -> Self {
        MatchRule { max_distance: 64, ratio: 0.8 }
    }
}

/// Matches `frame`'s descriptors to `learned` (each a point index and one
/// of its descriptors) by nearest Hamming distance: the nearest point
/// within `max_distance`, clearly nearer than any other point (the ratio
/// test), and whose own nearest frame descriptor it is (the mutual test).
/// Returns (frame index, point index, distance).
pub fn match_descriptors(
    frame: &[Descriptor],
    learned: &[(usize, Descriptor)],
    rule: &MatchRule,
) -> Vec<(usize, usize, u32)> {
    // the distances are popcounts: compiled a second time with the CPU's
    // own instruction (x86-64's baseline has none), taken when it has it
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("popcnt") && std::env::var_os("WAYMARK_NO_SIMD").is_none() {
        // SAFETY: the CPU was checked for popcnt
        return unsafe { match_popcnt(frame, learned, rule) };
    }
    match_body(frame, learned, rule)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "popcnt")]
unsafe fn match_popcnt(
    frame: &[Descriptor],
    learned: &[(usize, Descriptor)],
    rule: &MatchRule,
) -> Vec<(usize, usize, u32)> {
    match_body(frame, learned, rule)
}

#[inline(always)]
fn match_body(frame: &[Descriptor], learned: &[(usize, Descriptor)], rule: &MatchRule) -> Vec<(usize, usize, u32)> {
    let n_points = learned.iter().map(|(p, _)| p + 1).max().unwrap_or(0);
    let mut best_of_point = vec![(u32::MAX, usize::MAX); n_points];
    let mut candidates = Vec::new();
    for (fi, d) in frame.iter().enumerate() {
        let (mut b1, mut p1, mut b2) = (u32::MAX, usize::MAX, u32::MAX);
        for (p, l) in learned {
            let dist = d.distance(l);
            let e = &mut best_of_point[*p];
            if dist < e.0 {
                *e = (dist, fi);
            }
            if *p == p1 {
                b1 = b1.min(dist);
            } else if dist < b1 {
                b2 = b1;
                (b1, p1) = (dist, *p);
            } else if dist < b2 {
                b2 = dist;
            }
        }
        if p1 != usize::MAX && b1 <= rule.max_distance && (b1 as f32) < rule.ratio * b2 as f32 {
            candidates.push((fi, p1, b1));
        }
    }
    candidates.retain(|(fi, p, _)| best_of_point[*p].1 == *fi);
    candidates
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frontend::image::Gray;

    /// A textured image: smooth noise with blobs (corners at many scales).
    fn texture(w: usize, h: usize, seed: u64) -> Gray {
        let mut g = Gray::new(w, h);
        let mut s = seed;
        let mut next = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 33) as f32 / (1u64 << 31) as f32
        };
        let blobs: Vec<(f32, f32, f32, f32)> =
            (0..300).map(|_| (next() * w as f32, next() * h as f32, 2.0 + 8.0 * next(), 255.0 * next())).collect();
        for y in 0..h {
            for x in 0..w {
                let mut v = 60.0;
                for &(bx, by, r, a) in &blobs {
                    if (x as f32 - bx).abs() < r && (y as f32 - by).abs() < r {
                        v = a;
                    }
                }
                g.data[y * w + x] = v;
            }
        }
        g
    }

    /// The image rotated by `a` about its center (bilinear), and where a
    /// pixel of the original lands.
    fn rotated(g: &Gray, a: f64) -> (Gray, impl Fn(Vec2) -> Vec2) {
        let (cx, cy) = (g.w as f64 / 2.0, g.h as f64 / 2.0);
        let (s, c) = a.sin_cos();
        let mut out = Gray::new(g.w, g.h);
        for y in 0..g.h {
            for x in 0..g.w {
                // inverse map: out(x) = g(R^-1 (x - c) + c)
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                let (u, v) = (c * dx + s * dy + cx, -s * dx + c * dy + cy);
                out.data[y * g.w + x] = g.sample(u as f32, v as f32);
            }
        }
        (out, move |p: Vec2| {
            let (dx, dy) = (p.x - cx, p.y - cy);
            Vec2::new(c * dx - s * dy + cx, s * dx + c * dy + cy)
        })
    }

    /// Rotation invariance, the property the steering is for: the same
    /// texture rotated by 30 degrees is matched back, most matches landing
    /// within 3 px of where the rotation sends their keypoint. Measured:
    /// 253 matches of about 600 keypoints, 94 % right; unsteered (angle 0)
    /// the same descriptors give 10 matches, 1 right.
    #[test]
    fn keypoints_match_across_a_rotation() {
        let g = texture(320, 240, 7);
        let (r, send) = rotated(&g, 30f64.to_radians());
        let o = OrbOptions { n_features: 600, ..OrbOptions::default() };
        let (ka, da) = detect_and_describe(&g, &o);
        let (kb, db) = detect_and_describe(&r, &o);
        assert!(ka.len() > 300 && kb.len() > 300, "{} and {} keypoints", ka.len(), kb.len());
        let learned: Vec<(usize, Descriptor)> = da.iter().copied().enumerate().collect();
        let m = match_descriptors(&db, &learned, &MatchRule::default());
        let right = m.iter().filter(|(fb, pa, _)| (send(ka[*pa].uv) - kb[*fb].uv).norm() < 3.0).count();
        assert!(m.len() >= 100, "{} matches", m.len());
        assert!(right as f64 >= 0.7 * m.len() as f64, "{right} of {} right", m.len());
    }

    /// The quotas fall with each level's area and sum to the request.
    #[test]
    fn level_quotas_follow_the_area() {
        let q = level_quotas(&OrbOptions::default(), 8);
        let total: usize = q.iter().sum();
        assert!((total as i64 - 1500).abs() <= 4, "{q:?}");
        assert!(q.windows(2).all(|w| w[1] < w[0]), "{q:?}");
        assert!((q[0] as f64 / q[1] as f64 - 1.2).abs() < 0.02, "{q:?}");
    }
}
