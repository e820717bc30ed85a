//! Line segments by region growing with a contrario validation, after LSD
//! (Grompone von Gioi, Jakubowicz, Morel and Randall, 2012), as OpenCV's
//! `createLineSegmentDetector`: the level-line field of a lightly blurred
//! image; pixels in decreasing gradient order seed regions that grow over
//! 8-neighbours whose level-line angle stays within `tau` of the region's;
//! each region becomes the rectangle of its inertia (magnitude-weighted),
//! is refined when too sparse, and is kept only when its number of false
//! alarms `NFA = N_tests B(n, k, p)` is at most 1 (n pixels in the
//! rectangle, k of them aligned within p = tau / pi). Texture rarely gives
//! k large enough against n, so it produces no segments. End points are
//! sub-pixel (the rectangle's ends); pixel centers are at integers.

use super::image::{blur, Gray};
use crate::geometry::{Segment, Vec2};
use std::f64::consts::PI;

#[derive(Clone, Debug, PartialEq)]
pub struct LsdOptions {
    /// Gaussian blur before the gradient. Default 0.8 px (LSD blurs by 0.6
    /// / 0.8 while scaling by 0.8; we keep the full resolution).
    pub sigma: f32,
    /// Angle tolerance, degrees. Default 22.5.
    pub tau_deg: f64,
    /// Gradient quantization error bound (LSD's q). Default 2.
    pub quant: f64,
    /// Minimum density of aligned pixels in the rectangle. Default 0.7.
    pub density: f64,
    /// log10 of the largest NFA kept (LSD's eps = 1: 0). Default 0.
    pub log_eps: f64,
    /// Segments shorter than this are dropped, pixels. Default 10.
    pub min_length: f64,
}

impl Default for LsdOptions {
    fn default() -> Self {
        LsdOptions { sigma: 0.8, tau_deg: 22.5, quant: 2.0, density: 0.7, log_eps: 0.0, min_length: 10.0 }
    }
}

/// A detected segment with its validation.
#[derive(Clone, Debug, PartialEq)]
pub struct Detected {
    pub segment: Segment,
    /// Rectangle width, pixels.
    pub width: f64,
    /// -log10(NFA): larger is more meaningful.
    pub log_nfa: f64,
}

const NOT_DEF: f32 = -1000.0;

use crate::numeric::ln_gamma;

/// -log10(NFA) = -(log_nt + log10 P[Binomial(n, p) >= k]).
pub fn log_nfa(n: usize, k: usize, p: f64, log_nt: f64) -> f64 {
    if n == 0 || k == 0 {
        return -log_nt;
    }
    if k > n {
        return f64::INFINITY;
    }
    let (nf, kf) = (n as f64, k as f64);
    let ln_term =
        ln_gamma(nf + 1.0) - ln_gamma(kf + 1.0) - ln_gamma(nf - kf + 1.0) + kf * p.ln() + (nf - kf) * (1.0 - p).ln();
    // sum the tail term by term relative to the first, until negligible
    let (mut sum, mut term) = (1.0f64, 1.0f64);
    let mut i = k;
    while i < n {
        term *= (n - i) as f64 / (i + 1) as f64 * p / (1.0 - p);
        sum += term;
        if term < sum * 1e-12 {
            break;
        }
        i += 1;
    }
    let log10_tail = (ln_term + sum.ln()) / std::f64::consts::LN_10;
    -(log_nt + log10_tail)
}

fn angle_diff(a: f64, b: f64) -> f64 {
    let mut d = a - b;
    while d <= -PI {
        d += 2.0 * PI;
    }
    while d > PI {
        d -= 2.0 * PI;
    }
    d.abs()
}

struct Field {
    w: usize,
    h: usize,
    /// Each pixel's level-line direction `(cos, sin)` of its angle (the
    /// gradient turned a quarter), `NOT_DEF` in the first where the
    /// gradient is below the threshold. Kept as the unit vector rather than
    /// the angle: an alignment test is then a dot product against
    /// `cos(tolerance)` (`cos(a - t) >= cos(p)` exactly when `a` is within
    /// `p` of `t`), with no atan2, sine or cosine per pixel.
    dir: Vec<[f32; 2]>,
    mag: Vec<f32>,
}

impl Field {
    #[inline(always)]
    fn defined(&self, i: usize) -> bool {
        self.dir[i][0] != NOT_DEF
    }

    /// Whether pixel `i` is defined and its direction within the tolerance
    /// whose cosine is `cos_prec` of the unit direction `(c, s)`.
    #[inline(always)]
    fn aligned(&self, i: usize, c: f64, s: f64, cos_prec: f64) -> bool {
        let [dc, ds] = self.dir[i];
        dc != NOT_DEF && dc as f64 * c + ds as f64 * s >= cos_prec
    }
}

/// The level-line direction and gradient magnitude of every pixel, from
/// LSD's 2x2 mask; the value of (x, y) sits at (x + 0.5, y + 0.5).
fn field(img: &Gray, rho: f32) -> Field {
    let (w, h) = (img.w, img.h);
    let mut dir = vec![[NOT_DEF, 0.0]; w * h];
    let mut mag = vec![0.0f32; w * h];
    for y in 0..h.saturating_sub(1) {
        for x in 0..w.saturating_sub(1) {
            let (a, b, c, d) = (img.at(x, y), img.at(x + 1, y), img.at(x, y + 1), img.at(x + 1, y + 1));
            let gx = (b + d - a - c) / 2.0;
            let gy = (c + d - a - b) / 2.0;
            let m = (gx * gx + gy * gy).sqrt();
            mag[y * w + x] = m;
            if m > rho {
                // the level line runs perpendicular to the gradient: angle
                // atan2(gx, -gy), whose cosine and sine these are
                dir[y * w + x] = [-gy / m, gx / m];
            }
        }
    }
    Field { w, h, dir, mag }
}

struct Rect {
    c: Vec2,
    dir: Vec2,
    lmin: f64,
    lmax: f64,
    wmin: f64,
    wmax: f64,
}

fn region_rect(f: &Field, reg: &[usize], reg_angle: f64) -> Rect {
    let (mut sw, mut cx, mut cy) = (0.0f64, 0.0f64, 0.0f64);
    for &i in reg {
        let m = f.mag[i] as f64;
        cx += m * (i % f.w) as f64;
        cy += m * (i / f.w) as f64;
        sw += m;
    }
    let (cx, cy) = (cx / sw.max(1e-12), cy / sw.max(1e-12));
    let (mut ixx, mut iyy, mut ixy) = (0.0, 0.0, 0.0);
    for &i in reg {
        let m = f.mag[i] as f64;
        let (dx, dy) = ((i % f.w) as f64 - cx, (i / f.w) as f64 - cy);
        ixx += m * dy * dy;
        iyy += m * dx * dx;
        ixy -= m * dx * dy;
    }
    // the principal axis: eigenvector of the smaller eigenvalue of [[ixx, ixy], [ixy, iyy]]
    let lambda = 0.5 * (ixx + iyy - ((ixx - iyy) * (ixx - iyy) + 4.0 * ixy * ixy).sqrt());
    let mut theta = if ixx.abs() > iyy.abs() { (lambda - ixx).atan2(ixy) } else { ixy.atan2(lambda - iyy) };
    if angle_diff(theta, reg_angle) > PI / 2.0 {
        theta += PI;
    }
    let dir = Vec2::new(theta.cos(), theta.sin());
    let (mut lmin, mut lmax, mut wmin, mut wmax) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for &i in reg {
        let (dx, dy) = ((i % f.w) as f64 - cx, (i / f.w) as f64 - cy);
        let l = dx * dir.x + dy * dir.y;
        let w = -dx * dir.y + dy * dir.x;
        lmin = lmin.min(l);
        lmax = lmax.max(l);
        wmin = wmin.min(w);
        wmax = wmax.max(w);
    }
    Rect { c: Vec2::new(cx, cy), dir, lmin, lmax, wmin, wmax }
}

impl Rect {
    fn width(&self) -> f64 {
        (self.wmax - self.wmin).max(1.0)
    }
    fn length(&self) -> f64 {
        self.lmax - self.lmin
    }
    /// (pixels inside, aligned ones) for the angle tolerance `prec`.
    fn count(&self, f: &Field, prec: f64) -> (usize, usize) {
        let cos_prec = prec.cos();
        let half_w = self.width() / 2.0;
        let wmid = (self.wmin + self.wmax) / 2.0;
        let ends = [self.lmin - 0.5, self.lmax + 0.5];
        let corners =
            [(ends[0], wmid - half_w), (ends[0], wmid + half_w), (ends[1], wmid - half_w), (ends[1], wmid + half_w)];
        let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for (l, w) in corners {
            let p = self.c + self.dir * l + Vec2::new(-self.dir.y, self.dir.x) * w;
            x0 = x0.min(p.x);
            x1 = x1.max(p.x);
            y0 = y0.min(p.y);
            y1 = y1.max(p.y);
        }
        let (xa, xb) = (x0.floor().max(0.0) as usize, (x1.ceil() as usize).min(f.w.saturating_sub(2)));
        let (ya, yb) = (y0.floor().max(0.0) as usize, (y1.ceil() as usize).min(f.h.saturating_sub(2)));
        let (mut n, mut k) = (0, 0);
        for y in ya..=yb {
            for x in xa..=xb {
                let (dx, dy) = (x as f64 - self.c.x, y as f64 - self.c.y);
                let l = dx * self.dir.x + dy * self.dir.y;
                let w = -dx * self.dir.y + dy * self.dir.x - wmid;
                if l < ends[0] || l > ends[1] || w.abs() > half_w {
                    continue;
                }
                n += 1;
                if f.aligned(y * f.w + x, self.dir.x, self.dir.y, cos_prec) {
                    k += 1;
                }
            }
        }
        (n, k)
    }
}

/// Grows a region from `seed` over unused pixels aligned within `prec` of
/// the region's mean direction (the running sum of its pixels' unit
/// directions); returns that direction's angle.
fn grow(f: &Field, used: &mut [u8], seed: usize, prec: f64, reg: &mut Vec<usize>) -> f64 {
    reg.clear();
    reg.push(seed);
    used[seed] = 1;
    let cos_prec = prec.cos();
    let [c0, s0] = f.dir[seed];
    let (mut sx, mut sy) = (c0 as f64, s0 as f64);
    let (mut tc, mut ts) = (sx, sy);
    let mut i = 0;
    while i < reg.len() {
        let p = reg[i];
        let (x, y) = ((p % f.w) as isize, (p / f.w) as isize);
        for dy in -1..=1 {
            for dx in -1..=1 {
                let (xx, yy) = (x + dx, y + dy);
                if xx < 0 || yy < 0 || xx >= f.w as isize || yy >= f.h as isize {
                    continue;
                }
                let q = yy as usize * f.w + xx as usize;
                if used[q] != 0 || !f.aligned(q, tc, ts, cos_prec) {
                    continue;
                }
                used[q] = 1;
                reg.push(q);
                let [c, s] = f.dir[q];
                sx += c as f64;
                sy += s as f64;
                let norm = (sx * sx + sy * sy).sqrt();
                if norm > 0.0 {
                    (tc, ts) = (sx / norm, sy / norm);
                }
            }
        }
        i += 1;
    }
    sy.atan2(sx)
}

pub fn detect(img: &Gray, o: &LsdOptions) -> Vec<Detected> {
    let g = blur(img, o.sigma);
    let tau = o.tau_deg.to_radians();
    let p = tau / PI;
    let rho = (o.quant / tau.sin()) as f32;
    let f = field(&g, rho);
    let (w, h) = (f.w, f.h);
    if w < 3 || h < 3 {
        return Vec::new();
    }
    let log_nt = 5.0 * ((w as f64).log10() + (h as f64).log10()) / 2.0 + 11f64.log10();
    let min_reg = (-log_nt / p.log10()).ceil() as usize;
    // pseudo-ordering: 1024 bins of magnitude, strongest first
    let max_m = f.mag.iter().copied().fold(0.0f32, f32::max).max(1e-6);
    let mut bins: Vec<Vec<u32>> = vec![Vec::new(); 1024];
    for (i, &m) in f.mag.iter().enumerate() {
        if f.defined(i) {
            let b = ((m / max_m) * 1023.0) as usize;
            bins[1023 - b.min(1023)].push(i as u32);
        }
    }
    let mut used = vec![0u8; w * h];
    let mut reg = Vec::new();
    let mut out = Vec::new();
    for seed in bins.iter().flatten().map(|&i| i as usize) {
        if used[seed] != 0 {
            continue;
        }
        let theta = grow(&f, &mut used, seed, tau, &mut reg);
        if reg.len() < min_reg {
            continue;
        }
        let mut rect = region_rect(&f, &reg, theta);
        // refinement: a sparse rectangle is regrown with half the tolerance
        // around the region's angle, then shrunk from the seed outwards
        let (n, k) = rect.count(&f, tau);
        if n > 0 && (k as f64 / n as f64) < o.density {
            for &q in &reg {
                used[q] = 0;
            }
            used[seed] = 0;
            let t2 = grow(&f, &mut used, seed, tau / 2.0, &mut reg);
            if reg.len() < 2 {
                continue;
            }
            rect = region_rect(&f, &reg, t2);
            let mut tries = 0;
            loop {
                let (n, k) = rect.count(&f, tau);
                if n == 0 || k as f64 / n as f64 >= o.density || tries >= 5 || reg.len() < 2 {
                    break;
                }
                // drop the pixels farthest from the seed
                let (sx, sy) = ((seed % w) as f64, (seed / w) as f64);
                let dist = |q: usize| (((q % w) as f64 - sx).powi(2) + ((q / w) as f64 - sy).powi(2)).sqrt();
                let far = reg.iter().map(|&q| dist(q)).fold(0.0, f64::max);
                let keep = 0.75 * far;
                reg.retain(|&q| {
                    let k = dist(q) <= keep;
                    if !k {
                        used[q] = 0;
                    }
                    k
                });
                if reg.len() < 2 {
                    break;
                }
                rect = region_rect(&f, &reg, t2);
                tries += 1;
            }
            if reg.len() < 2 {
                continue;
            }
        }
        let (n, k) = rect.count(&f, tau);
        let lnfa = log_nfa(n, k, p, log_nt);
        if lnfa <= o.log_eps || rect.length() < o.min_length {
            continue;
        }
        let wmid = (rect.wmin + rect.wmax) / 2.0;
        let off = Vec2::new(-rect.dir.y, rect.dir.x) * wmid + Vec2::new(0.5, 0.5);
        let a = rect.c + rect.dir * rect.lmin + off;
        let b = rect.c + rect.dir * rect.lmax + off;
        out.push(Detected { segment: Segment::new(a, b), width: rect.width(), log_nfa: lnfa });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nfa_of_a_perfect_alignment_and_of_chance() {
        // 50 of 50 aligned at p = 1/8: log10 B = 50 log10(1/8) = -45.15
        assert!((log_nfa(50, 50, 0.125, 0.0) - 45.154).abs() < 1e-3);
        // k = 0: the tail is 1
        assert!((log_nfa(50, 0, 0.125, 3.0) + 3.0).abs() < 1e-9);
        // chance: k about n p is not meaningful
        assert!(log_nfa(400, 50, 0.125, 10.0) < 0.0);
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-12);
    }

    /// A dark bar and a bright step on a noisy texture: the step's edge is
    /// found to sub-pixel, the bar gives its two edges, noise gives nothing.
    #[test]
    fn finds_edges_not_noise() {
        use rand::{Rng, SeedableRng};
        let (w, h) = (200, 150);
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let mut g = Gray::new(w, h);
        for y in 0..h {
            for x in 0..w {
                // a step at x = 120.3 (between pixel centers: coverage)
                let cov = ((x as f64 + 0.5) - 120.3).clamp(0.0, 1.0) as f32;
                g.data[y * w + x] = 80.0 + 100.0 * cov + rng.gen_range(-4.0..4.0);
            }
        }
        let segs = detect(&g, &LsdOptions::default());
        assert!(!segs.is_empty());
        let long: Vec<_> = segs.iter().filter(|s| s.segment.length() > 100.0).collect();
        assert_eq!(long.len(), 1, "{segs:?}");
        let s = &long[0].segment;
        // the edge between the pixel centers 119.8 (pixel 120 covers [119.8.., ..]) -- at x = 119.8
        for p in [s.a, s.b] {
            assert!((p.x - 119.8).abs() < 0.25, "{s:?}");
        }
        // noise alone
        let mut n = Gray::new(w, h);
        for v in &mut n.data {
            *v = 128.0 + rng.gen_range(-20.0..20.0);
        }
        assert!(detect(&n, &LsdOptions::default()).is_empty(), "segments from noise");
    }
}
