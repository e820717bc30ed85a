//! Pyramidal Lucas-Kanade (Bouguet's formulation, as OpenCV's
//! `calcOpticalFlowPyrLK`): per level from the top, the template window's
//! spatial gradient matrix G (Scharr gradients of the previous frame), then
//! Newton steps `G^-1 b` on the intensity difference until the step is
//! below `eps`; the result, doubled, starts the next level. A point fails
//! when G is near singular (its smaller eigenvalue per pixel below
//! `min_eig`), when it leaves the image, or when tracking it back from the
//! new frame does not return within `fb_threshold` (forward-backward check).

use super::image::Pyramid;
use crate::geometry::Vec2;

#[derive(Clone, Debug, PartialEq)]
pub struct LkOptions {
    /// Half-size of the window. Default 10 (21 x 21, OpenCV's default).
    pub radius: usize,
    /// Pyramid levels above the image. Default 3.
    pub levels: usize,
    /// Newton steps per level at most. Default 30.
    pub iterations: usize,
    /// Step size that ends the full-resolution level, pixels (coarser levels
    /// scale it). Default 0.01, as OpenCV.
    pub eps: f32,
    /// Smaller eigenvalue of G per window pixel at least (intensities
    /// 0-255). Default 1e-2 (OpenCV's 1e-4 on intensities scaled to 0-1 is
    /// 6.5 here; ours also drops the flat windows, but keeps edges' ends).
    pub min_eig: f32,
    /// Forward-backward distance at most, pixels (0: no check). Default 1.
    pub fb_threshold: f32,
}

impl Default for LkOptions {
    fn default() -> Self {
        LkOptions { radius: 10, levels: 3, iterations: 30, eps: 0.01, min_eig: 1e-2, fb_threshold: 1.0 }
    }
}

/// Tracks one point from `prev` to `next`, starting from `guess` (in
/// `next`'s pixels; `None`: the point itself).
pub fn track_point(prev: &Pyramid, next: &Pyramid, p: Vec2, guess: Option<Vec2>, o: &LkOptions) -> Option<Vec2> {
    track_point_with(prev, next, p, guess, o, &mut Vec::new())
}

/// [`track_point`] with a reusable buffer for the template and its gradients;
/// compiled a second time for AVX2 and FMA, taken when the CPU has them
/// (the window loops vectorize 8 lanes wide; the default x86-64 target
/// stops at SSE2).
fn track_point_with(
    prev: &Pyramid,
    next: &Pyramid,
    p: Vec2,
    guess: Option<Vec2>,
    o: &LkOptions,
    scratch: &mut Vec<f32>,
) -> Option<Vec2> {
    #[cfg(target_arch = "x86_64")]
    if super::simd_enabled() {
        // SAFETY: simd_enabled checked the CPU for both features
        return unsafe { track_point_avx2(prev, next, p, guess, o, scratch) };
    }
    track_point_body(prev, next, p, guess, o, scratch, false)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn track_point_avx2(
    prev: &Pyramid,
    next: &Pyramid,
    p: Vec2,
    guess: Option<Vec2>,
    o: &LkOptions,
    scratch: &mut Vec<f32>,
) -> Option<Vec2> {
    track_point_body(prev, next, p, guess, o, scratch, true)
}

/// `out[i] = u0 r0[i] + u1 r0[i + 1] + u2 r1[i] + u3 r1[i + 1]`: one
/// window row sampled at a fixed sub-pixel offset (8 lanes with AVX2 when `avx`).
/// The whole window's `sum (T - J) (Ix, Iy)` with AVX2. The template's rows
/// are `stride` floats apart, `stride` a multiple of 8 whose lanes beyond the
/// window hold zero gradients: every row is whole chunks of plain loads (no
/// masked tail: `vmaskmovps` costs several times a load on AMD's cores),
/// and the lanes past the window add `(T - J) * 0`. Two pairs of
/// accumulators (even and odd chunks) halve the chain of dependent FMAs.
/// `(x0, y0)` is the window's top-left pixel in `img`, which holds `stride +
/// 1` floats from there on each of the window's rows and the one below (the
/// caller checks it).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn window_error_avx2(img: &super::image::Gray, x0: isize, y0: isize, win: &Window, u: [f32; 4]) -> (f32, f32) {
    use std::arch::x86_64::*;
    let Window { t, gx, gy, wl, stride } = *win;
    debug_assert!(stride % 8 == 0 && stride >= wl && x0 >= 0 && y0 >= 0);
    debug_assert!((y0 as usize + wl) * img.w + x0 as usize + stride < img.data.len());
    debug_assert!(t.len() >= wl * stride && gx.len() >= wl * stride && gy.len() >= wl * stride);
    let (w00, w10, w01, w11) = (_mm256_set1_ps(u[0]), _mm256_set1_ps(u[1]), _mm256_set1_ps(u[2]), _mm256_set1_ps(u[3]));
    let (mut s0, mut s1, mut s2, mut s3) =
        (_mm256_setzero_ps(), _mm256_setzero_ps(), _mm256_setzero_ps(), _mm256_setzero_ps());
    for row in 0..wl {
        let o0 = (y0 as usize + row) * img.w + x0 as usize;
        let (r0, r1) = (img.data.as_ptr().add(o0), img.data.as_ptr().add(o0 + img.w));
        let k = row * stride;
        let (tp, xp, yp) = (t.as_ptr().add(k), gx.as_ptr().add(k), gy.as_ptr().add(k));
        // T - J over the 8 lanes from `i`
        let diff = |i: usize| {
            let jv = _mm256_fmadd_ps(
                w11,
                _mm256_loadu_ps(r1.add(i + 1)),
                _mm256_fmadd_ps(
                    w01,
                    _mm256_loadu_ps(r1.add(i)),
                    _mm256_fmadd_ps(
                        w10,
                        _mm256_loadu_ps(r0.add(i + 1)),
                        _mm256_mul_ps(w00, _mm256_loadu_ps(r0.add(i))),
                    ),
                ),
            );
            _mm256_sub_ps(_mm256_loadu_ps(tp.add(i)), jv)
        };
        let mut i = 0;
        while i + 16 <= stride {
            let (d0, d1) = (diff(i), diff(i + 8));
            s0 = _mm256_fmadd_ps(d0, _mm256_loadu_ps(xp.add(i)), s0);
            s1 = _mm256_fmadd_ps(d0, _mm256_loadu_ps(yp.add(i)), s1);
            s2 = _mm256_fmadd_ps(d1, _mm256_loadu_ps(xp.add(i + 8)), s2);
            s3 = _mm256_fmadd_ps(d1, _mm256_loadu_ps(yp.add(i + 8)), s3);
            i += 16;
        }
        if i < stride {
            let d0 = diff(i);
            s0 = _mm256_fmadd_ps(d0, _mm256_loadu_ps(xp.add(i)), s0);
            s1 = _mm256_fmadd_ps(d0, _mm256_loadu_ps(yp.add(i)), s1);
        }
    }
    let mut b0 = [0.0f32; 8];
    let mut b1 = [0.0f32; 8];
    _mm256_storeu_ps(b0.as_mut_ptr(), _mm256_add_ps(s0, s2));
    _mm256_storeu_ps(b1.as_mut_ptr(), _mm256_add_ps(s1, s3));
    (b0.iter().sum(), b1.iter().sum())
}

#[inline(always)]
fn bilinear_row(r0: &[f32], r1: &[f32], u: [f32; 4], out: &mut [f32], avx: bool) {
    let wl = out.len();
    let mut start = 0;
    #[cfg(target_arch = "x86_64")]
    if avx {
        // SAFETY: as in `row_error`: the AVX2+FMA path only, loads and
        // stores of 8 floats inside the slices (r0, r1 hold wl + 1)
        unsafe {
            use std::arch::x86_64::*;
            let (w00, w10, w01, w11) =
                (_mm256_set1_ps(u[0]), _mm256_set1_ps(u[1]), _mm256_set1_ps(u[2]), _mm256_set1_ps(u[3]));
            while start + 8 <= wl {
                let i = start;
                let a = _mm256_loadu_ps(r0.as_ptr().add(i));
                let b = _mm256_loadu_ps(r0.as_ptr().add(i + 1));
                let c = _mm256_loadu_ps(r1.as_ptr().add(i));
                let d = _mm256_loadu_ps(r1.as_ptr().add(i + 1));
                let v =
                    _mm256_fmadd_ps(w11, d, _mm256_fmadd_ps(w01, c, _mm256_fmadd_ps(w10, b, _mm256_mul_ps(w00, a))));
                _mm256_storeu_ps(out.as_mut_ptr().add(i), v);
                start += 8;
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = avx;
    for i in start..wl {
        out[i] = u[0] * r0[i] + u[1] * r0[i + 1] + u[2] * r1[i] + u[3] * r1[i + 1];
    }
}

/// One window row's share of the Newton step's right side: `sum (T - J)
/// (Ix, Iy)` with `J` bilinear from the rows `r0`, `r1` (weights `u`);
/// 8 lanes at a time with AVX2 and FMA when `avx` (the caller checked the
/// CPU), else plain.
#[inline(always)]
fn row_error(r0: &[f32], r1: &[f32], t: &[f32], gx: &[f32], gy: &[f32], u: [f32; 4], avx: bool) -> (f32, f32) {
    let wl = t.len();
    let (mut e0, mut e1) = (0.0f32, 0.0f32);
    let mut start = 0;
    #[cfg(target_arch = "x86_64")]
    if avx {
        // SAFETY: `avx` is only true on the AVX2+FMA path, taken after the
        // CPU check; every load reads 8 floats inside the slices (i + 8 <= wl
        // and r0, r1 hold wl + 1)
        unsafe {
            use std::arch::x86_64::*;
            let (w00, w10, w01, w11) =
                (_mm256_set1_ps(u[0]), _mm256_set1_ps(u[1]), _mm256_set1_ps(u[2]), _mm256_set1_ps(u[3]));
            let (mut s0, mut s1) = (_mm256_setzero_ps(), _mm256_setzero_ps());
            while start + 8 <= wl {
                let i = start;
                let a = _mm256_loadu_ps(r0.as_ptr().add(i));
                let b = _mm256_loadu_ps(r0.as_ptr().add(i + 1));
                let c = _mm256_loadu_ps(r1.as_ptr().add(i));
                let d = _mm256_loadu_ps(r1.as_ptr().add(i + 1));
                let jv =
                    _mm256_fmadd_ps(w11, d, _mm256_fmadd_ps(w01, c, _mm256_fmadd_ps(w10, b, _mm256_mul_ps(w00, a))));
                let diff = _mm256_sub_ps(_mm256_loadu_ps(t.as_ptr().add(i)), jv);
                s0 = _mm256_fmadd_ps(diff, _mm256_loadu_ps(gx.as_ptr().add(i)), s0);
                s1 = _mm256_fmadd_ps(diff, _mm256_loadu_ps(gy.as_ptr().add(i)), s1);
                start += 8;
            }
            let mut b0 = [0.0f32; 8];
            let mut b1 = [0.0f32; 8];
            _mm256_storeu_ps(b0.as_mut_ptr(), s0);
            _mm256_storeu_ps(b1.as_mut_ptr(), s1);
            e0 = b0.iter().sum();
            e1 = b1.iter().sum();
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = avx;
    for i in start..wl {
        let jv = u[0] * r0[i] + u[1] * r0[i + 1] + u[2] * r1[i] + u[3] * r1[i + 1];
        let diff = t[i] - jv;
        e0 += diff * gx[i];
        e1 += diff * gy[i];
    }
    (e0, e1)
}

/// The border a pyramid level needs for every window LK reads to lie
/// inside it: a point is followed to `r` beyond the edge, its window
/// reaches `r` further and bilinear sampling one pixel more.
pub fn lk_pad(o: &LkOptions) -> usize {
    2 * o.radius + 2
}

/// Where window `(bx - r ..= bx + r + 1, by - r ..= by + r + 1)` of level `l`
/// is read from as whole rows: the padded level with its border (its
/// offset), or the level itself when the window lies inside it; `None`:
/// pixel by pixel, clamped.
#[inline(always)]
fn window_source<'a>(
    padded: &Option<&'a [super::image::PaddedLevel]>,
    l: usize,
    level: Level<'a>,
    bx: isize,
    by: isize,
    r: isize,
) -> Option<(Level<'a>, isize)> {
    if let Some(pl) = padded.and_then(|p| p.get(l)) {
        let pd = pl.pad as isize;
        let (w, h) = (pl.img.w as isize, pl.img.h as isize);
        if bx - r + pd >= 0 && by - r + pd >= 0 && bx + r + 1 + pd < w && by + r + 1 + pd < h {
            return Some((Level { img: &pl.img, gx: &pl.gx, gy: &pl.gy }, pd));
        }
    }
    let img = level.img;
    (bx - r >= 0 && by - r >= 0 && bx + r + 1 < img.w as isize && by + r + 1 < img.h as isize).then_some((level, 0))
}

/// A pyramid level's image and its gradients.
#[derive(Clone, Copy)]
struct Level<'a> {
    img: &'a super::image::Gray,
    gx: &'a super::image::Gray,
    gy: &'a super::image::Gray,
}

/// The template window and its gradients: `wl` rows, `stride` floats apart
/// (a multiple of 8; the lanes past the window zero).
#[derive(Clone, Copy)]
struct Window<'s> {
    t: &'s [f32],
    gx: &'s [f32],
    gy: &'s [f32],
    wl: usize,
    stride: usize,
}

/// The bilinear weights of a point's fractional offset `(ax, ay)`.
#[inline(always)]
fn bilinear_weights(ax: f32, ay: f32) -> [f32; 4] {
    [(1.0 - ax) * (1.0 - ay), ax * (1.0 - ay), (1.0 - ax) * ay, ax * ay]
}

/// The template and its gradients at `(px, py)` of `level` (rows from the
/// padded level `src` when the window lies in it, else pixel by pixel,
/// clamped) into `t`, `tix`, `tiy`: the window's fractional offset is the
/// same for every pixel, so the bilinear weights are computed once.
#[inline(always)]
fn fill_template(
    src: Option<(Level, isize)>,
    level: Level,
    (px, py): (f32, f32),
    r: isize,
    stride: usize,
    (tmpl, tix, tiy): (&mut [f32], &mut [f32], &mut [f32]),
    avx: bool,
) {
    let wl = (2 * r + 1) as usize;
    let (fx, fy) = (px.floor(), py.floor());
    let u = bilinear_weights(px - fx, py - fy);
    let [w00, w10, w01, w11] = u;
    let (bx, by) = (fx as isize, fy as isize);
    let mut k = 0;
    for dy in -r..=r {
        let y = by + dy;
        if let Some((sl, pd)) = src {
            // rows straight from the buffers, 8 lanes at a time with AVX2
            let xs = (bx - r + pd) as usize;
            let (o0, o1) = ((y + pd) as usize * sl.img.w + xs, (y + pd + 1) as usize * sl.img.w + xs);
            let n = wl + 1;
            let (i0, i1) = (&sl.img.data[o0..o0 + n], &sl.img.data[o1..o1 + n]);
            let (x0, x1) = (&sl.gx.data[o0..o0 + n], &sl.gx.data[o1..o1 + n]);
            let (y0, y1) = (&sl.gy.data[o0..o0 + n], &sl.gy.data[o1..o1 + n]);
            bilinear_row(i0, i1, u, &mut tmpl[k..k + wl], avx);
            bilinear_row(x0, x1, u, &mut tix[k..k + wl], avx);
            bilinear_row(y0, y1, u, &mut tiy[k..k + wl], avx);
            k += stride;
            continue;
        }
        for dx in -r..=r {
            let x = bx + dx;
            let bil = |g: &super::image::Gray| {
                w00 * g.clamped(x, y)
                    + w10 * g.clamped(x + 1, y)
                    + w01 * g.clamped(x, y + 1)
                    + w11 * g.clamped(x + 1, y + 1)
            };
            tmpl[k] = bil(level.img);
            let (ix, iy) = (bil(level.gx), bil(level.gy));
            tix[k] = ix;
            tiy[k] = iy;
            k += 1;
        }
        k += stride - wl;
    }
}

/// One level's Lucas-Kanade solve: the next frame's level, its padded
/// copy, the point and the template there, and the template's gradient
/// matrix `G = [a b; b c]` with its determinant.
struct LevelSolve<'a> {
    jimg: &'a super::image::Gray,
    jpad: &'a Option<&'a [super::image::PaddedLevel]>,
    l: usize,
    p: (f32, f32),
    win: Window<'a>,
    g: [f32; 4],
}

impl LevelSolve<'_> {
    /// `sum (T - J) (Ix, Iy)` over the window with `J` read at `(qx, qy)`.
    #[inline(always)]
    fn error_at(&self, qx: f32, qy: f32, r: isize, avx: bool) -> (f32, f32) {
        let (jimg, Window { t: tmpl, gx: tix, gy: tiy, wl, stride }) = (self.jimg, self.win);
        let (gxf, gyf) = (qx.floor(), qy.floor());
        let u = bilinear_weights(qx - gxf, qy - gyf);
        let [u00, u10, u01, u11] = u;
        let (jx, jy) = (gxf as isize, gyf as isize);
        let flat = Level { img: jimg, gx: jimg, gy: jimg };
        let jsrc = window_source(self.jpad, self.l, flat, jx, jy, r).map(|(sl, pd)| (sl.img, pd));
        #[cfg(target_arch = "x86_64")]
        if let (Some((si, pd)), true) = (jsrc, avx) {
            let (x0, y0) = ((jx - r + pd) as usize, (jy - r + pd) as usize);
            // the whole chunks read `stride + 1` floats of each row and
            // the one below: past the window's end, inside the buffer
            if (y0 + wl) * si.w + x0 + stride < si.data.len() {
                // SAFETY: `avx` only on the AVX2+FMA path (the CPU was
                // checked); the window lies inside the (padded) image and
                // every read inside its buffer (checked just above)
                return unsafe { window_error_avx2(si, x0 as isize, y0 as isize, &self.win, u) };
            }
        }
        let (mut e0, mut e1) = (0.0f32, 0.0f32);
        let mut k = 0;
        for dy in -r..=r {
            let (y0, y1) = (jy + dy, jy + dy + 1);
            if let Some((si, pd)) = jsrc {
                // exact-length slices and 8 lanes of partial sums, so the
                // compiler drops the bounds checks and vectorizes
                let xs = (jx - r + pd) as usize;
                let o0 = (y0 + pd) as usize * si.w + xs;
                let o1 = (y1 + pd) as usize * si.w + xs;
                let (r0, r1) = (&si.data[o0..o0 + wl + 1], &si.data[o1..o1 + wl + 1]);
                let (t, gxs, gys) = (&tmpl[k..k + wl], &tix[k..k + wl], &tiy[k..k + wl]);
                let (a0, a1) = row_error(r0, r1, t, gxs, gys, u, avx);
                e0 += a0;
                e1 += a1;
            } else {
                for dx in 0..wl {
                    let x0 = jx - r + dx as isize;
                    let jv = u00 * jimg.clamped(x0, y0)
                        + u10 * jimg.clamped(x0 + 1, y0)
                        + u01 * jimg.clamped(x0, y1)
                        + u11 * jimg.clamped(x0 + 1, y1);
                    let diff = tmpl[k + dx] - jv;
                    e0 += diff * tix[k + dx];
                    e1 += diff * tiy[k + dx];
                }
            }
            k += stride;
        }
        (e0, e1)
    }

    /// The level's Newton iterations from the displacement `d`: the step
    /// `v` found (zero when a coarse level leaves the image), or `None`
    /// when the point leaves the image at full resolution.
    #[inline(always)]
    fn iterate(&self, d: [f32; 2], o: &LkOptions, avx: bool) -> Option<[f32; 2]> {
        let (r, l, jimg) = (o.radius as isize, self.l, self.jimg);
        let [a, b, c, det] = self.g;
        let (px, py) = self.p;
        let mut v = [0.0f32; 2];
        let mut prev = [0.0f32; 2];
        for it in 0..o.iterations {
            let (qx, qy) = (px + d[0] + v[0], py + d[1] + v[1]);
            if qx < -(r as f32)
                || qy < -(r as f32)
                || qx >= (jimg.w as isize + r) as f32
                || qy >= (jimg.h as isize + r) as f32
            {
                // left the image: fatal at full resolution; at a coarse
                // level the level's steps are dropped and the guess goes on
                return (l > 0).then_some([0.0, 0.0]);
            }
            let (e0, e1) = self.error_at(qx, qy, r, avx);
            let step = [(c * e0 - b * e1) / det, (a * e1 - b * e0) / det];
            // an oscillation between two points: settle halfway (as OpenCV)
            if it > 0 && (step[0] + prev[0]).abs() < o.eps && (step[1] + prev[1]).abs() < o.eps {
                v[0] += step[0] * 0.5;
                v[1] += step[1] * 0.5;
                break;
            }
            v[0] += step[0];
            v[1] += step[1];
            prev = step;
            // ran beyond the window: no convergence to wait for
            if v[0].abs().max(v[1].abs()) > r as f32 {
                break;
            }
            // a coarse level only has to hand the next one a start: its
            // tolerance grows with its scale (full resolution keeps `eps`)
            let eps = o.eps * (1u32 << l) as f32;
            if step[0] * step[0] + step[1] * step[1] < eps * eps {
                break;
            }
        }
        Some(v)
    }
}

/// `(sum ix^2, sum ix iy, sum iy^2)` in eight lanes of partial sums (the
/// form the compiler vectorizes), added up at the end.
#[inline(always)]
fn gram(ix: &[f32], iy: &[f32]) -> (f32, f32, f32) {
    let (mut a, mut b, mut c) = ([0.0f32; 8], [0.0f32; 8], [0.0f32; 8]);
    let (cx, cy) = (ix.chunks_exact(8), iy.chunks_exact(8));
    let (rx, ry) = (cx.remainder(), cy.remainder());
    for (x, y) in cx.zip(cy) {
        for l in 0..8 {
            a[l] += x[l] * x[l];
            b[l] += x[l] * y[l];
            c[l] += y[l] * y[l];
        }
    }
    for (l, (x, y)) in rx.iter().zip(ry).enumerate() {
        a[l] += x * x;
        b[l] += x * y;
        c[l] += y * y;
    }
    (a.iter().sum(), b.iter().sum(), c.iter().sum())
}

#[inline(always)]
fn track_point_body(
    prev: &Pyramid,
    next: &Pyramid,
    p: Vec2,
    guess: Option<Vec2>,
    o: &LkOptions,
    scratch: &mut Vec<f32>,
    avx: bool,
) -> Option<Vec2> {
    let r = o.radius as isize;
    // levels at least two windows across: on smaller ones the window is
    // mostly replicated border and the steps are not to be trusted
    let fits = |p: &Pyramid, l: usize| p.levels[l].w.min(p.levels[l].h) as isize >= 2 * (2 * r + 1);
    let nl = (0..prev.levels.len().min(next.levels.len()).min(o.levels + 1))
        .take_while(|&l| l == 0 || (fits(prev, l) && fits(next, l)))
        .count();
    let wl = (2 * r + 1) as usize;
    let n = wl * wl;
    // the template's rows `stride` floats apart, the lanes past the window
    // zero (whole 8-lane chunks a row for the AVX2 pass)
    let stride = wl.div_ceil(8) * 8;
    let (prev_padded, next_padded) = (prev.padded(lk_pad(o)), next.padded(lk_pad(o)));
    scratch.clear();
    scratch.resize(3 * wl * stride, 0.0);
    let (tmpl, rest) = scratch.split_at_mut(wl * stride);
    let (tix, tiy) = rest.split_at_mut(wl * stride);
    let p = [p.x as f32, p.y as f32];
    let g0 = guess.map(|g| [g.x as f32, g.y as f32]).unwrap_or(p);
    // the displacement guess at the top level
    let top = (nl - 1) as i32;
    let scale_top = 0.5f32.powi(top);
    let mut d = [(g0[0] - p[0]) * scale_top, (g0[1] - p[1]) * scale_top];
    for l in (0..nl).rev() {
        let s = 0.5f32.powi(l as i32);
        let level = Level { img: &prev.levels[l], gx: &prev.gx[l], gy: &prev.gy[l] };
        let (px, py) = (p[0] * s, p[1] * s);
        let (bx, by) = (px.floor() as isize, py.floor() as isize);
        // the rows to read the window from: the padded level (its border
        // replicates the edge, as `clamped` does), or the level itself when
        // the window lies inside it; else pixel by pixel, clamped
        let src = window_source(&prev_padded, l, level, bx, by, r);
        fill_template(src, level, (px, py), r, stride, (&mut *tmpl, &mut *tix, &mut *tiy), avx);
        // G over the whole window at once: eight partial sums a lane (a
        // single running sum is one long chain of dependent additions)
        let (a, b, c) = gram(tix, tiy);
        let det = a * c - b * b;
        let min_eig = ((a + c) - ((a - c) * (a - c) + 4.0 * b * b).sqrt()) / (2.0 * n as f32);
        if min_eig < o.min_eig || det.abs() < 1e-9 {
            // as OpenCV: a coarse level without structure is skipped (the
            // guess carries on); only the full-resolution level must have it
            if l == 0 {
                return None;
            }
            d = [2.0 * d[0], 2.0 * d[1]];
            continue;
        }
        let win = Window { t: tmpl, gx: tix, gy: tiy, wl, stride };
        let solve = LevelSolve { jimg: &next.levels[l], jpad: &next_padded, l, p: (px, py), win, g: [a, b, c, det] };
        let mut v = solve.iterate(d, o, avx)?;
        // a coarse level's move beyond its window is a false match: dropped
        if l > 0 && v[0].abs().max(v[1].abs()) > r as f32 {
            v = [0.0, 0.0];
        }
        d = [d[0] + v[0], d[1] + v[1]];
        if l > 0 {
            d = [2.0 * d[0], 2.0 * d[1]];
        }
    }
    let out = Vec2::new((p[0] + d[0]) as f64, (p[1] + d[1]) as f64);
    let (w, h) = (next.levels[0].w as f64, next.levels[0].h as f64);
    (out.x >= 0.0 && out.y >= 0.0 && out.x <= w - 1.0 && out.y <= h - 1.0 && out.x.is_finite()).then_some(out)
}

/// Tracks every point, with the forward-backward check; the work is split
/// over the machine's cores.
pub fn track(prev: &Pyramid, next: &Pyramid, pts: &[Vec2], o: &LkOptions) -> Vec<Option<Vec2>> {
    let one = |p: &Vec2, buf: &mut Vec<f32>| {
        let q = track_point_with(prev, next, *p, None, o, buf)?;
        if o.fb_threshold > 0.0 {
            let back = track_point_with(next, prev, q, Some(*p), o, buf)?;
            if (back - p).norm() > o.fb_threshold as f64 {
                return None;
            }
        }
        Some(q)
    };
    // the padded levels, built here once rather than by the first worker
    let _ = (prev.padded(lk_pad(o)), next.padded(lk_pad(o)));
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).min(8);
    // The points in image order (bands of 32 rows, left to right), so that
    // neighbouring windows share the cache lines of the rows they read: the
    // tracks come in the order the detector ranked them, scattered over the
    // image, and their windows' rows were read from memory each time.
    // Each point is tracked alone, so the order changes no result.
    let mut order: Vec<usize> = (0..pts.len()).collect();
    let band = |p: &Vec2| if p.y.is_finite() { (p.y / 32.0).max(0.0) as usize } else { usize::MAX };
    order.sort_by(|&a, &b| {
        (band(&pts[a]), pts[a].x).partial_cmp(&(band(&pts[b]), pts[b].x)).unwrap_or(std::cmp::Ordering::Equal)
    });
    let run = |c: &[usize]| {
        let mut buf = Vec::new();
        c.iter().map(|&i| one(&pts[i], &mut buf)).collect::<Vec<_>>()
    };
    let sorted: Vec<Option<Vec2>> = if threads <= 1 || pts.len() < 64 {
        run(&order)
    } else {
        let chunk = pts.len().div_ceil(threads);
        std::thread::scope(|s| {
            let handles: Vec<_> = order.chunks(chunk).map(|c| s.spawn(move || run(c))).collect();
            // (a worker's panic is passed on: dropping its points would misalign the rest)
            handles.into_iter().flat_map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e))).collect()
        })
    };
    let mut out = vec![None; pts.len()];
    for (&i, r) in order.iter().zip(sorted) {
        out[i] = r;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::image::{blur, Gray, Pyramid};
    use super::*;

    fn texture(w: usize, h: usize, shift: (f32, f32)) -> Gray {
        let mut g = Gray::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let (u, v) = (x as f32 - shift.0, y as f32 - shift.1);
                g.data[y * w + x] = 128.0 + 50.0 * (u * 0.21).sin() * (v * 0.17).cos() + 30.0 * ((u + v) * 0.09).sin();
            }
        }
        blur(&g, 0.5)
    }

    /// The AVX2/FMA LK (explicit 8-lane intrinsics with fused multiply-adds)
    /// against the scalar LK from the same points: the fused rounding moves
    /// a result by about 1e-5 px (measured 7.6e-6), so the bound is
    /// 1e-3 px, a thousandth of the one-pixel error a broken scalar window
    /// row would make; and both track the same points. Skipped, with a
    /// message, without AVX2 and FMA.
    #[test]
    fn lk_simd_and_scalar_agree() {
        #[cfg(target_arch = "x86_64")]
        {
            if !(std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")) {
                eprintln!("no AVX2/FMA here: only the scalar path exists");
                return;
            }
            let (a, b) = (texture(160, 120, (0.0, 0.0)), texture(160, 120, (5.6, 3.1)));
            let (pa, pb) = (Pyramid::new(&a, 3), Pyramid::new(&b, 3));
            let o = LkOptions::default();
            let (mut s1, mut s2) = (Vec::new(), Vec::new());
            let mut worst = 0.0f64;
            let mut tracked = 0;
            for i in 0..6 {
                for j in 0..5 {
                    let p = Vec2::new(30.0 + 19.0 * i as f64 + 0.37, 25.0 + 16.0 * j as f64 + 0.61);
                    let scalar = track_point_body(&pa, &pb, p, None, &o, &mut s1, false);
                    // SAFETY: the CPU was checked for both features above
                    let simd = unsafe { track_point_avx2(&pa, &pb, p, None, &o, &mut s2) };
                    match (scalar, simd) {
                        (Some(x), Some(y)) => {
                            worst = worst.max((x - y).norm());
                            tracked += 1;
                        }
                        (None, None) => {}
                        other => panic!("{p:?}: scalar and SIMD disagree on tracking: {other:?}"),
                    }
                }
            }
            eprintln!("LK: {tracked} points, largest SIMD-scalar difference {worst:.2e} px");
            assert!(tracked >= 25 && worst < 1e-3, "{tracked} tracked, {worst} px apart");
        }
    }

    /// A smooth texture moved by (7.3, -4.6) px: points are tracked to within
    /// a twentieth of a pixel, and pass the forward-backward check.
    #[test]
    fn tracks_a_shifted_texture() {
        let (a, b) = (texture(160, 120, (0.0, 0.0)), texture(160, 120, (7.3, -4.6)));
        let (pa, pb) = (Pyramid::new(&a, 3), Pyramid::new(&b, 3));
        let pts: Vec<Vec2> = (0..5)
            .flat_map(|i| (0..4).map(move |j| Vec2::new(40.0 + 18.0 * i as f64, 35.0 + 15.0 * j as f64)))
            .collect();
        let out = track(&pa, &pb, &pts, &LkOptions::default());
        for (p, q) in pts.iter().zip(&out) {
            let fwd = track_point(&pa, &pb, *p, None, &LkOptions::default());
            let q = q.unwrap_or_else(|| panic!("{p:?} not tracked; forward alone: {fwd:?}"));
            let err = (q - p - Vec2::new(7.3, -4.6)).norm();
            assert!(err < 0.05, "{p:?} -> {q:?}: {err} px off");
        }
        // a blank frame: nothing survives (into it, the backward check has a
        // flat template; out of it, the forward one)
        let flat = Pyramid::new(&Gray { w: 160, h: 120, data: vec![100.0; 160 * 120] }, 3);
        assert!(track(&pa, &flat, &pts, &LkOptions::default()).iter().all(|q| q.is_none()));
        assert!(track(&flat, &pb, &pts, &LkOptions::default()).iter().all(|q| q.is_none()));
    }
}
