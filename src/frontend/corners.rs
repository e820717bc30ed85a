//! Corners as `goodFeaturesToTrack` + `cornerSubPix` find them: the minimum
//! eigenvalue of the 3x3-summed gradient structure tensor (Shi-Tomasi; or
//! Harris' response), 3x3 non-maximum suppression, a quality threshold
//! relative to the strongest, a minimum distance kept greedily from the
//! strongest down; then an even spread (a cap per grid cell, lifted when it
//! would leave the count short) and sub-pixel refinement by the gradient-
//! orthogonality condition (Foerstner, as `cornerSubPix`).

use super::image::{sobel, Gray};
use crate::geometry::Vec2;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Response {
    MinEigen,
    Harris,
}

#[derive(Clone, Debug, PartialEq)]
pub struct CornerOptions {
    /// At most this many. Default 500.
    pub max_corners: usize,
    /// Response threshold as a fraction of the strongest. Default 0.01.
    pub quality: f32,
    /// Pixels between corners at least. Default 7.
    pub min_distance: f32,
    /// Default min-eigenvalue.
    pub response: Response,
    /// Cells per image side for the even spread (0: none). Default 8.
    pub grid: usize,
    /// Half-size of the sub-pixel window (0: none). Default 3 (7 x 7).
    pub subpix_radius: usize,
}

impl Default for CornerOptions {
    fn default() -> Self {
        CornerOptions {
            max_corners: 500,
            quality: 0.01,
            min_distance: 7.0,
            response: Response::MinEigen,
            grid: 8,
            subpix_radius: 3,
        }
    }
}

/// The corner response of every pixel (zero on the 2-pixel border).
pub fn response(img: &Gray, kind: Response) -> Gray {
    let (gx, gy) = sobel(img);
    response_from(&gx, &gy, kind)
}

fn response_from(gx: &Gray, gy: &Gray, kind: Response) -> Gray {
    #[cfg(target_arch = "x86_64")]
    if super::simd_enabled() {
        // SAFETY: simd_enabled checked the CPU for both features
        return unsafe { response_avx2(gx, gy, kind) };
    }
    response_body(gx, gy, kind)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn response_avx2(gx: &Gray, gy: &Gray, kind: Response) -> Gray {
    response_body(gx, gy, kind)
}

/// The response from the gradients in one pass over the rows: each row's
/// products and their horizontal 3-sums go to a ring of three row buffers,
/// the vertical 3-sum of those gives the row's response, so no full-size
/// product image is allocated (their page faults dominated). The sums are taken in the order the separable box filter took them, so
/// the values are the same to the bit.
#[inline(always)]
fn response_body(gx: &Gray, gy: &Gray, kind: Response) -> Gray {
    let (w, h) = (gx.w, gx.h);
    let mut out = Gray::new(w, h);
    if w < 5 || h < 5 {
        return out;
    }
    // ring[(y % 3)]: the horizontal sums of row y (xx, xy, yy), at x in 1..w-1
    let mut ring = vec![[vec![0.0f32; w], vec![0.0f32; w], vec![0.0f32; w]]; 3];
    let mut prod = [vec![0.0f32; w], vec![0.0f32; w], vec![0.0f32; w]];
    let mut hsum = |y: usize, dst: &mut [Vec<f32>; 3]| {
        let (a, b) = (&gx.data[y * w..(y + 1) * w], &gy.data[y * w..(y + 1) * w]);
        for x in 0..w {
            prod[0][x] = a[x] * a[x];
            prod[1][x] = a[x] * b[x];
            prod[2][x] = b[x] * b[x];
        }
        for (d, p) in dst.iter_mut().zip(&prod) {
            let len = w - 2;
            let o = &mut d[1..1 + len];
            o.fill(0.0);
            for i in 0..3 {
                for (v, s) in o.iter_mut().zip(&p[i..i + len]) {
                    *v += s;
                }
            }
        }
    };
    for y in 1..3 {
        hsum(y, &mut ring[y % 3]);
    }
    let mut col = [vec![0.0f32; w], vec![0.0f32; w], vec![0.0f32; w]];
    for y in 2..h - 2 {
        hsum(y + 1, &mut ring[(y + 1) % 3]);
        for (ch, c) in col.iter_mut().enumerate() {
            c.fill(0.0);
            for r in [y - 1, y, y + 1] {
                for (v, s) in c.iter_mut().zip(&ring[r % 3][ch]) {
                    *v += s;
                }
            }
        }
        let row = &mut out.data[y * w..(y + 1) * w];
        for x in 2..w - 2 {
            let (a, b, c) = (col[0][x], col[1][x], col[2][x]);
            row[x] = match kind {
                Response::MinEigen => {
                    let half = (a + c) / 2.0;
                    half - (((a - c) / 2.0).powi(2) + b * b).sqrt()
                }
                Response::Harris => a * c - b * b - 0.04 * (a + c) * (a + c),
            };
        }
    }
    out
}

/// The response's 3x3 local maxima above `thr` (two pixels in from the
/// border), as (response, x, y).
fn local_maxima(r: &Gray, thr: f32) -> Vec<(f32, usize, usize)> {
    let (w, h) = (r.w, r.h);
    let mut cand: Vec<(f32, usize, usize)> = Vec::new();
    for y in 2..h.saturating_sub(2) {
        for x in 2..w.saturating_sub(2) {
            let v = r.data[y * w + x];
            if v <= thr {
                continue;
            }
            let mut is_max = true;
            'n: for dy in -1isize..=1 {
                for dx in -1isize..=1 {
                    if (dx != 0 || dy != 0) && r.clamped(x as isize + dx, y as isize + dy) > v {
                        is_max = false;
                        break 'n;
                    }
                }
            }
            if is_max {
                cand.push((v, x, y));
            }
        }
    }
    cand
}

/// Detects corners, strongest first, keeping `min_distance` from `occupied`
/// (e.g. live tracks) and from each other.
pub fn detect(img: &Gray, opts: &CornerOptions, occupied: &[Vec2]) -> Vec<Vec2> {
    let (gx, gy) = sobel(img);
    let r = response_from(&gx, &gy, opts.response);
    let (w, h) = (img.w, img.h);
    let max = r.data.iter().copied().fold(0.0f32, f32::max);
    if max <= 0.0 || opts.max_corners == 0 {
        return Vec::new();
    }
    let mut cand = local_maxima(&r, max * opts.quality);
    cand.sort_by(|a, b| b.0.total_cmp(&a.0));
    // greedy minimum distance with a grid of min_distance cells
    let md = opts.min_distance.max(1.0);
    let (cw, ch) = ((w as f32 / md).ceil() as usize + 1, (h as f32 / md).ceil() as usize + 1);
    let mut cells: Vec<Vec<Vec2>> = vec![Vec::new(); cw * ch];
    let cell_of = |p: &Vec2| ((p.x as f32 / md) as usize).min(cw - 1) + ((p.y as f32 / md) as usize).min(ch - 1) * cw;
    let free = |cells: &Vec<Vec<Vec2>>, p: &Vec2| {
        let (cx, cy) = ((p.x as f32 / md) as isize, (p.y as f32 / md) as isize);
        for yy in (cy - 1).max(0)..=(cy + 1).min(ch as isize - 1) {
            for xx in (cx - 1).max(0)..=(cx + 1).min(cw as isize - 1) {
                for q in &cells[yy as usize * cw + xx as usize] {
                    if (q - p).norm_squared() < (md * md) as f64 {
                        return false;
                    }
                }
            }
        }
        true
    };
    for p in occupied {
        if p.x >= 0.0 && p.y >= 0.0 {
            let c = cell_of(p);
            cells[c].push(*p);
        }
    }
    // the even spread: a cap per grid cell on the first pass
    let g = opts.grid.max(1);
    let cap = if opts.grid == 0 { usize::MAX } else { (2 * opts.max_corners).div_ceil(g * g).max(1) };
    let spread_cell = |x: usize, y: usize| (x * g / w).min(g - 1) + (y * g / h).min(g - 1) * g;
    let mut per_cell = vec![0usize; g * g];
    for p in occupied {
        if p.x >= 0.0 && p.y >= 0.0 && (p.x as usize) < w && (p.y as usize) < h {
            per_cell[spread_cell(p.x as usize, p.y as usize)] += 1;
        }
    }
    let mut out = Vec::new();
    let mut skipped = Vec::new();
    for &(v, x, y) in &cand {
        if out.len() >= opts.max_corners {
            break;
        }
        let p = Vec2::new(x as f64, y as f64);
        if !free(&cells, &p) {
            continue;
        }
        let sc = spread_cell(x, y);
        if per_cell[sc] >= cap {
            skipped.push((v, x, y));
            continue;
        }
        per_cell[sc] += 1;
        let c = cell_of(&p);
        cells[c].push(p);
        out.push(p);
    }
    // fill up from what the cap held back, strongest first
    for &(_, x, y) in &skipped {
        if out.len() >= opts.max_corners {
            break;
        }
        let p = Vec2::new(x as f64, y as f64);
        if free(&cells, &p) {
            let c = cell_of(&p);
            cells[c].push(p);
            out.push(p);
        }
    }
    if opts.subpix_radius > 0 {
        let sp = SubPix::new(opts.subpix_radius);
        for p in &mut out {
            *p = sp.refine(&gx, &gy, *p);
        }
    }
    out
}

/// Positions tracked into a frame moved onto its sub-pixel corner (the
/// refinement from where LK left each, kept when within 1.5 px of it), so
/// that tracks do not drift with appearance frame on frame; `radius` 0
/// leaves them. `pyr` is the frame's pyramid (its own full-resolution gradients).
pub fn settle(pyr: &super::image::Pyramid, moved: &mut [Option<Vec2>], radius: usize) {
    if radius == 0 {
        return;
    }
    let sp = SubPix::new(radius);
    for q in moved.iter_mut().flatten() {
        let r = sp.refine(&pyr.gx[0], &pyr.gy[0], *q);
        if (r - *q).norm() <= 1.5 {
            *q = r;
        }
    }
}

/// Sub-pixel refinement: the point q where the window's gradients are
/// orthogonal to (p - q), `q = (sum G G^T)^-1 sum G G^T p`, Gaussian-
/// weighted, iterated (at most 8 times: it settles in 2-4); the start is
/// kept when q would move beyond the window.
pub fn refine(gx: &Gray, gy: &Gray, start: Vec2, radius: usize) -> Vec2 {
    SubPix::new(radius).refine(gx, gy, start)
}

/// [`refine`] with its Gaussian window computed once, for many points.
pub struct SubPix {
    radius: usize,
    wts: Vec<f64>,
}

impl SubPix {
    pub fn new(radius: usize) -> Self {
        let r = radius as isize;
        let s2 = (radius as f32 / 2.0).max(0.5).powi(2) * 2.0;
        let wts =
            (-r..=r).flat_map(|dy| (-r..=r).map(move |dx| (-((dx * dx + dy * dy) as f32) / s2).exp() as f64)).collect();
        SubPix { radius, wts }
    }

    pub fn refine(&self, gx: &Gray, gy: &Gray, start: Vec2) -> Vec2 {
        let radius = self.radius;
        let r = radius as isize;
        let n = 2 * radius + 1;
        let wts = &self.wts;
        let mut q = start;
        for _ in 0..8 {
            let (mut a, mut b, mut c, mut bx, mut by) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
            // every sample shares q's sub-pixel offset: one set of bilinear weights
            let (fx, fy) = (q.x.floor(), q.y.floor());
            let (ax, ay) = ((q.x - fx) as f32, (q.y - fy) as f32);
            let (w00, w10, w01, w11) = ((1.0 - ax) * (1.0 - ay), ax * (1.0 - ay), (1.0 - ax) * ay, ax * ay);
            let (ix0, iy0) = (fx as isize, fy as isize);
            let inside = ix0 - r >= 0 && iy0 - r >= 0 && ix0 + r + 1 < gx.w as isize && iy0 + r + 1 < gx.h as isize;
            let mut add = |j: usize, i: usize, ix: f32, iy: f32| {
                let (px, py) = (q.x + i as f64 - r as f64, q.y + j as f64 - r as f64);
                let wgt = wts[j * n + i];
                let (ix, iy) = (ix as f64, iy as f64);
                let (xx, xy, yy) = (ix * ix * wgt, ix * iy * wgt, iy * iy * wgt);
                a += xx;
                b += xy;
                c += yy;
                bx += xx * px + xy * py;
                by += xy * px + yy * py;
            };
            if inside {
                // the window's rows as slices (no clamping, no bounds checks per sample)
                let (x0, y0) = ((ix0 - r) as usize, (iy0 - r) as usize);
                for j in 0..n {
                    let (o0, o1) = ((y0 + j) * gx.w + x0, (y0 + j + 1) * gx.w + x0);
                    let (g0, g1) = (&gx.data[o0..o0 + n + 1], &gx.data[o1..o1 + n + 1]);
                    let (h0, h1) = (&gy.data[o0..o0 + n + 1], &gy.data[o1..o1 + n + 1]);
                    for i in 0..n {
                        let ix = w00 * g0[i] + w10 * g0[i + 1] + w01 * g1[i] + w11 * g1[i + 1];
                        let iy = w00 * h0[i] + w10 * h0[i + 1] + w01 * h1[i] + w11 * h1[i + 1];
                        add(j, i, ix, iy);
                    }
                }
            } else {
                for j in 0..n {
                    for i in 0..n {
                        let (x, y) = (ix0 + i as isize - r, iy0 + j as isize - r);
                        let bil = |g: &Gray| {
                            w00 * g.clamped(x, y)
                                + w10 * g.clamped(x + 1, y)
                                + w01 * g.clamped(x, y + 1)
                                + w11 * g.clamped(x + 1, y + 1)
                        };
                        add(j, i, bil(gx), bil(gy));
                    }
                }
            }
            let det = a * c - b * b;
            if det.abs() <= 1e-12 * (a * c).abs().max(1e-30) {
                return q;
            }
            let next = Vec2::new((c * bx - b * by) / det, (a * by - b * bx) / det);
            let step = (next - q).norm();
            q = next;
            if step < 0.01 {
                break;
            }
        }
        if (q - start).norm() > radius as f64 || !q.x.is_finite() || !q.y.is_finite() {
            start
        } else {
            q
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2/FMA build of the corner response against the scalar one on
    /// the same gradients, both responses: equal to the bit (the same code
    /// compiled twice). Skipped, with a message, without AVX2 and FMA.
    #[test]
    fn response_simd_and_scalar_agree() {
        #[cfg(target_arch = "x86_64")]
        {
            if !(std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")) {
                eprintln!("no AVX2/FMA here: only the scalar path exists");
                return;
            }
            let g = super::super::image::tests::test_image(83, 45);
            let (gx, gy) = sobel(&g);
            for kind in [Response::MinEigen, Response::Harris] {
                let scalar = response_body(&gx, &gy, kind);
                // SAFETY: the CPU was checked for both features above
                let simd = unsafe { response_avx2(&gx, &gy, kind) };
                assert_eq!(scalar.data, simd.data, "{kind:?}");
            }
        }
    }

    /// The one-pass response against its definition: the products' 3x3
    /// box sums by the separable filter, then the response, equal to the bit.
    #[test]
    fn the_one_pass_response_is_the_box_filtered_one() {
        let g = super::super::image::tests::test_image(83, 45);
        let (gx, gy) = sobel(&g);
        let (w, h) = (gx.w, gx.h);
        let prod = |f: &dyn Fn(f32, f32) -> f32| {
            let mut o = Gray::new(w, h);
            for i in 0..w * h {
                o.data[i] = f(gx.data[i], gy.data[i]);
            }
            super::super::image::separable(&o, &[1.0, 1.0, 1.0])
        };
        let (sxx, sxy, syy) = (prod(&|a, _| a * a), prod(&|a, b| a * b), prod(&|_, b| b * b));
        for kind in [Response::MinEigen, Response::Harris] {
            let r = response_from(&gx, &gy, kind);
            for y in 0..h {
                for x in 0..w {
                    let i = y * w + x;
                    let (a, b, c) = (sxx.data[i], sxy.data[i], syy.data[i]);
                    let want = if x < 2 || y < 2 || x + 2 >= w || y + 2 >= h {
                        0.0
                    } else {
                        match kind {
                            Response::MinEigen => (a + c) / 2.0 - (((a - c) / 2.0).powi(2) + b * b).sqrt(),
                            Response::Harris => a * c - b * b - 0.04 * (a + c) * (a + c),
                        }
                    };
                    assert_eq!(r.data[i].to_bits(), want.to_bits(), "{kind:?} at ({x}, {y})");
                }
            }
        }
    }

    /// A bright square on a dark ground, blurred: its four corners are found
    /// within 0.3 px after refinement. (The refinement pulls a blurred corner
    /// about 0.2 px inward; OpenCV's cornerSubPix on the same image gives the
    /// same points to 0.02 px: 19.890, 12.308 for the corner at 19.8, 12.1.)
    #[test]
    fn finds_the_corners_of_a_square_to_sub_pixel() {
        let (w, h) = (64, 48);
        let mut g = Gray::new(w, h);
        // square covering x in [20.3, 40.3), y in [12.6, 32.6): anti-aliased coverage
        let cover = |lo: f64, hi: f64, p: usize| {
            let (a, b) = (p as f64, p as f64 + 1.0);
            (b.min(hi) - a.max(lo)).clamp(0.0, 1.0)
        };
        for y in 0..h {
            for x in 0..w {
                g.data[y * w + x] = (20.0 + 200.0 * cover(20.3, 40.3, x) * cover(12.6, 32.6, y)) as f32;
            }
        }
        let g = super::super::image::blur(&g, 0.7);
        let found = detect(&g, &CornerOptions { max_corners: 10, subpix_radius: 4, ..CornerOptions::default() }, &[]);
        // pixel centers at integers: the square's corners are at (20.3-0.5, 12.6-0.5) etc.
        let truth = [(19.8, 12.1), (39.8, 12.1), (19.8, 32.1), (39.8, 32.1)];
        for (tx, ty) in truth {
            let t = Vec2::new(tx, ty);
            let d = found.iter().map(|p| (p - t).norm()).fold(f64::INFINITY, f64::min);
            assert!(d < 0.3, "corner {t:?}: nearest found {d} px away ({found:?})");
        }
    }
}
