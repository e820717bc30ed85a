//! Grey images as `f32` buffers, with what the detectors and the tracker
//! need: separable Gaussian blur, Sobel and Scharr gradients, the pyramid of
//! `pyrDown` (5-tap binomial, then every other pixel), and bilinear samples.
//! (`imageproc` filters `u8`/`u16` images with one allocation a call; the
//! pyramid and Lucas-Kanade need `f32` sub-pixel samples, so these are ours.)

use image::DynamicImage;

#[derive(Clone, Debug, PartialEq)]
pub struct Gray {
    pub w: usize,
    pub h: usize,
    pub data: Vec<f32>,
}

impl Gray {
    pub fn new(w: usize, h: usize) -> Self {
        Gray { w, h, data: vec![0.0; w * h] }
    }

    pub fn from_image(img: &DynamicImage) -> Self {
        let g = img.to_luma8();
        let (w, h) = (g.width() as usize, g.height() as usize);
        Gray { w, h, data: g.into_raw().into_iter().map(f32::from).collect() }
    }

    #[inline]
    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.w + x]
    }

    /// The pixel at (x, y) with the border replicated.
    #[inline]
    pub fn clamped(&self, x: isize, y: isize) -> f32 {
        let xi = x.clamp(0, self.w as isize - 1) as usize;
        let yi = y.clamp(0, self.h as isize - 1) as usize;
        self.data[yi * self.w + xi]
    }

    /// Bilinear sample at (x, y) in pixel coordinates (pixel centers at
    /// integers), border replicated.
    #[inline]
    pub fn sample(&self, x: f32, y: f32) -> f32 {
        let (x0, y0) = (x.floor(), y.floor());
        let (ax, ay) = (x - x0, y - y0);
        let (xi, yi) = (x0 as isize, y0 as isize);
        let a = self.clamped(xi, yi);
        let b = self.clamped(xi + 1, yi);
        let c = self.clamped(xi, yi + 1);
        let d = self.clamped(xi + 1, yi + 1);
        (a * (1.0 - ax) + b * ax) * (1.0 - ay) + (c * (1.0 - ax) + d * ax) * ay
    }

    /// Standard deviation of the pixel values: a blank frame has about none.
    pub fn std_dev(&self) -> f32 {
        let n = self.data.len().max(1) as f64;
        let mean = self.data.iter().map(|&v| v as f64).sum::<f64>() / n;
        (self.data.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n).sqrt() as f32
    }
}

/// Convolves rows then columns with the same odd kernel, border replicated
/// (compiled a second time for AVX2 and FMA, taken when the CPU has them).
pub fn separable(img: &Gray, k: &[f32]) -> Gray {
    #[cfg(target_arch = "x86_64")]
    if super::simd_enabled() {
        // SAFETY: simd_enabled checked the CPU for both features
        return unsafe { separable_avx2(img, k) };
    }
    separable_body(img, k)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn separable_avx2(img: &Gray, k: &[f32]) -> Gray {
    separable_body(img, k)
}

#[inline(always)]
fn separable_body(img: &Gray, k: &[f32]) -> Gray {
    let r = (k.len() / 2) as isize;
    let (w, h) = (img.w, img.h);
    let mut tmp = Gray::new(w, h);
    let ru = r as usize;
    for y in 0..h {
        let row = &img.data[y * w..(y + 1) * w];
        let out = &mut tmp.data[y * w..(y + 1) * w];
        // the interior, tap by tap over the row (no clamping; vectorizes)
        if w > 2 * ru {
            let len = w - 2 * ru;
            let o = &mut out[ru..ru + len];
            o.fill(0.0);
            for (i, kv) in k.iter().enumerate() {
                for (d, s) in o.iter_mut().zip(&row[i..i + len]) {
                    *d += kv * s;
                }
            }
        }
        for x in (0..w).filter(|&x| x < ru || x + ru >= w) {
            let mut s = 0.0;
            for (i, kv) in k.iter().enumerate() {
                let xx = (x as isize + i as isize - r).clamp(0, w as isize - 1) as usize;
                s += kv * row[xx];
            }
            out[x] = s;
        }
    }
    let mut out = Gray::new(w, h);
    for y in 0..h {
        for (i, kv) in k.iter().enumerate() {
            let yy = (y as isize + i as isize - r).clamp(0, h as isize - 1) as usize;
            let src = &tmp.data[yy * w..(yy + 1) * w];
            let dst = &mut out.data[y * w..(y + 1) * w];
            for x in 0..w {
                dst[x] += kv * src[x];
            }
        }
    }
    out
}

/// Gaussian blur with this sigma (radius 3 sigma).
pub fn blur(img: &Gray, sigma: f32) -> Gray {
    if sigma <= 0.0 {
        return img.clone();
    }
    let r = (3.0 * sigma).ceil().max(1.0) as isize;
    let mut k: Vec<f32> = (-r..=r).map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let s: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    separable(img, &k)
}

/// 3x3 gradients `(d/dx, d/dy)`: `smooth` across and `[-1 0 1] / 2` along,
/// the smoothing weights summing to 1 (Sobel: [1 2 1] / 4; Scharr: [3 10 3] / 16).
fn gradients(img: &Gray, smooth: [f32; 3]) -> (Gray, Gray) {
    let (w, h) = (img.w, img.h);
    let (mut gx, mut gy) = (Gray::new(w, h), Gray::new(w, h));
    for y in 0..h {
        let ym = y.saturating_sub(1);
        let yp = (y + 1).min(h - 1);
        let (ra, rb, rc) =
            (&img.data[ym * w..(ym + 1) * w], &img.data[y * w..(y + 1) * w], &img.data[yp * w..(yp + 1) * w]);
        for x in 1..w.saturating_sub(1) {
            // the interior, from three row slices
            let dx = smooth[0] * (ra[x + 1] - ra[x - 1])
                + smooth[1] * (rb[x + 1] - rb[x - 1])
                + smooth[2] * (rc[x + 1] - rc[x - 1]);
            let dy =
                smooth[0] * (rc[x - 1] - ra[x - 1]) + smooth[1] * (rc[x] - ra[x]) + smooth[2] * (rc[x + 1] - ra[x + 1]);
            gx.data[y * w + x] = dx * 0.5;
            gy.data[y * w + x] = dy * 0.5;
        }
        for x in [0, w - 1] {
            let xm = x.saturating_sub(1);
            let xp = (x + 1).min(w - 1);
            let p = |xx: usize, yy: usize| img.data[yy * w + xx];
            let dx = smooth[0] * (p(xp, ym) - p(xm, ym))
                + smooth[1] * (p(xp, y) - p(xm, y))
                + smooth[2] * (p(xp, yp) - p(xm, yp));
            let dy = smooth[0] * (p(xm, yp) - p(xm, ym))
                + smooth[1] * (p(x, yp) - p(x, ym))
                + smooth[2] * (p(xp, yp) - p(xp, ym));
            gx.data[y * w + x] = dx * 0.5;
            gy.data[y * w + x] = dy * 0.5;
        }
    }
    (gx, gy)
}

pub fn sobel(img: &Gray) -> (Gray, Gray) {
    gradients(img, [0.25, 0.5, 0.25])
}

pub fn scharr(img: &Gray) -> (Gray, Gray) {
    gradients(img, [3.0 / 16.0, 10.0 / 16.0, 3.0 / 16.0])
}

/// Half the size: the binomial [1 4 6 4 1] / 16 blur, then every other pixel.
pub fn pyr_down(img: &Gray) -> Gray {
    let b = separable(img, &[1.0 / 16.0, 4.0 / 16.0, 6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0]);
    let (w, h) = (img.w.div_ceil(2), img.h.div_ceil(2));
    let mut out = Gray::new(w, h);
    for y in 0..h {
        for x in 0..w {
            out.data[y * w + x] = b.at((2 * x).min(img.w - 1), (2 * y).min(img.h - 1));
        }
    }
    out
}

/// An image pyramid with each level's Scharr gradients (for Lucas-Kanade).
#[derive(Clone, Debug)]
pub struct Pyramid {
    pub levels: Vec<Gray>,
    pub gx: Vec<Gray>,
    pub gy: Vec<Gray>,
    /// The levels with a replicated border ([`Pyramid::padded`]), built at
    /// the first request.
    padded: std::sync::OnceLock<Vec<PaddedLevel>>,
}

/// A pyramid level's image and gradients with `pad` pixels of replicated
/// border on every side (as OpenCV's LK pyramid has its window's width of
/// border), so that a window near the edge reads the values
/// [`Gray::clamped`] gives straight from the rows.
#[derive(Clone, Debug)]
pub struct PaddedLevel {
    pub pad: usize,
    pub img: Gray,
    pub gx: Gray,
    pub gy: Gray,
}

/// `g` with `pad` pixels of its edge replicated on every side.
pub fn pad_replicate(g: &Gray, pad: usize) -> Gray {
    let (w, h) = (g.w + 2 * pad, g.h + 2 * pad);
    let mut out = Gray::new(w, h);
    for y in 0..h {
        let src = &g.data[(y.saturating_sub(pad)).min(g.h - 1) * g.w..][..g.w];
        let row = &mut out.data[y * w..(y + 1) * w];
        row[..pad].fill(src[0]);
        row[pad..pad + g.w].copy_from_slice(src);
        row[pad + g.w..].fill(src[g.w - 1]);
    }
    out
}

impl Pyramid {
    /// `levels` levels above the base (0: the image alone), fewer when the image gets small.
    pub fn new(img: &Gray, levels: usize) -> Self {
        let mut ls = vec![img.clone()];
        while ls.len() <= levels {
            let last = ls.last().expect("one level");
            if last.w < 16 || last.h < 16 {
                break;
            }
            ls.push(pyr_down(last));
        }
        let (gx, gy): (Vec<Gray>, Vec<Gray>) = ls.iter().map(scharr).unzip();
        Pyramid { levels: ls, gx, gy, padded: std::sync::OnceLock::new() }
    }

    /// Every level padded by `pad` ([`PaddedLevel`]); built once, at the
    /// first call (`None` when a later call asks for more border).
    pub fn padded(&self, pad: usize) -> Option<&[PaddedLevel]> {
        let levels = self.padded.get_or_init(|| {
            (0..self.levels.len())
                .map(|l| PaddedLevel {
                    pad,
                    img: pad_replicate(&self.levels[l], pad),
                    gx: pad_replicate(&self.gx[l], pad),
                    gy: pad_replicate(&self.gy[l], pad),
                })
                .collect()
        });
        levels.first().is_none_or(|l| l.pad >= pad).then_some(levels.as_slice())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A textured test image with edges, odd size (the vector loops' tails).
    pub(crate) fn test_image(w: usize, h: usize) -> Gray {
        let mut g = Gray::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let (u, v) = (x as f32, y as f32);
                let step = if (x / 7 + y / 5) % 2 == 0 { 40.0 } else { 0.0 };
                g.data[y * w + x] = 100.0 + step + 30.0 * (u * 0.31).sin() * (v * 0.23).cos();
            }
        }
        g
    }

    /// The AVX2/FMA build of the separable filter against the scalar one on
    /// the same input: the same code compiled twice, without fused
    /// multiply-adds in Rust's float semantics, so equal to the bit; a
    /// scalar path off by a pixel or a tap fails. (Skipped, with a message,
    /// on a CPU without AVX2 and FMA.)
    #[test]
    fn separable_simd_and_scalar_agree() {
        #[cfg(target_arch = "x86_64")]
        {
            if !(std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")) {
                eprintln!("no AVX2/FMA here: only the scalar path exists");
                return;
            }
            let g = test_image(77, 41);
            for k in [vec![0.25f32, 0.5, 0.25], vec![0.05, 0.1, 0.2, 0.3, 0.2, 0.1, 0.05]] {
                let scalar = separable_body(&g, &k);
                // SAFETY: the CPU was checked for both features above
                let simd = unsafe { separable_avx2(&g, &k) };
                assert_eq!(scalar.data, simd.data, "kernel of {} taps", k.len());
            }
        }
    }

    #[test]
    fn gradients_and_samples_of_a_ramp() {
        // I = 2x + 3y
        let mut g = Gray::new(20, 10);
        for y in 0..10 {
            for x in 0..20 {
                g.data[y * 20 + x] = 2.0 * x as f32 + 3.0 * y as f32;
            }
        }
        let (gx, gy) = sobel(&g);
        assert!((gx.at(5, 5) - 2.0).abs() < 1e-5 && (gy.at(5, 5) - 3.0).abs() < 1e-5);
        let (sx, sy) = scharr(&g);
        assert!((sx.at(5, 5) - 2.0).abs() < 1e-5 && (sy.at(5, 5) - 3.0).abs() < 1e-5);
        assert!((g.sample(4.25, 3.5) - (8.5 + 10.5)).abs() < 1e-4);
        let b = blur(&g, 1.0);
        assert!((b.at(10, 5) - g.at(10, 5)).abs() < 1e-3, "a ramp survives a blur");
        let p = pyr_down(&g);
        assert_eq!((p.w, p.h), (10, 5));
        assert!((p.at(3, 2) - g.at(6, 4)).abs() < 1e-3);
        let pyr = Pyramid::new(&g, 3);
        assert_eq!(pyr.levels.len(), 1, "a 20 x 10 image has no room for levels");
    }
}
