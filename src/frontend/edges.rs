//! Moving edges along the model (ViSP's `vpMe`, Harris' RAPID): each model
//! line the pose sees is projected, sampled every `step` pixels, and each
//! sample searches up to `range` pixels along the line's normal for the
//! intensity edge parallel to it, with an oriented mask; the site found is
//! a point on the model line's image, measured directly (the thesis' E_3
//! distance, one row a site).
//!
//! ViSP convolves the image with one of 180 precomputed integer masks at
//! integer pixels and keeps the strongest site; here the 5 x 5 mask is laid
//! along the projected line itself (bilinear samples, no quantized
//! orientation) and the strongest response is refined to a fraction of a
//! pixel by a parabola through it and its two neighbours along the normal.
//! As in ViSP, a site's contrast must continue its line's contrast of the
//! last frame (the likelihood test with `mu1`, `mu2`: between `1 - mu1` and
//! `1 + mu2` times it, same sign) and exceed `threshold` grey levels; of
//! the candidates left, ViSP keeps the strongest, and here the strongest
//! weighted by a Gaussian of its offset (sigma half the range), so that a
//! stronger edge a few pixels off (a texture edge, a neighbouring line)
//! does not take the site from the one the prediction is on.

use super::image::Gray;
use crate::geometry::{Intrinsics, Pose, Segment, Vec2};
use crate::model::visibility::Visibility;
use crate::model::Model;

/// The moving-edge settings; defaults are `teabox.xml`'s `<ecm>`.
#[derive(Clone, Debug, PartialEq)]
pub struct EdgeOptions {
    /// Mask size (pixels, odd): its half is the reach across the edge. Default 5.
    pub mask_size: usize,
    /// Search range along the normal, pixels each way. Default 8.
    pub range: usize,
    /// Least contrast of a site, grey levels (ViSP's normalized threshold). Default 20.
    pub threshold: f64,
    /// The contrast continuity test: a site's contrast within `1 - mu1` and
    /// `1 + mu2` of its line's last one. Defaults 0.5 and 0.5.
    pub mu1: f64,
    pub mu2: f64,
    /// Distance between samples along a projected line, pixels. Default 4.
    pub step: f64,
}

impl Default for EdgeOptions {
    fn default() -> Self {
        EdgeOptions { mask_size: 5, range: 8, threshold: 20.0, mu1: 0.5, mu2: 0.5, step: 4.0 }
    }
}

/// One site found: where, its contrast (signed: the side of the normal
/// that is brighter), and the sample it searched from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Site {
    pub uv: Vec2,
    pub contrast: f64,
    pub from: Vec2,
}

/// The sites of one model line, with the projected line they searched from.
#[derive(Clone, Debug, PartialEq)]
pub struct LineSites {
    pub line: usize,
    pub projected: Segment,
    pub sites: Vec<Site>,
    /// Samples that found no site (no edge, too weak, or contrast broken).
    pub missed: usize,
}

impl LineSites {
    /// The line's contrast: the median of its sites' (0 without sites).
    pub fn contrast(&self) -> f64 {
        let mut c: Vec<f64> = self.sites.iter().map(|s| s.contrast).collect();
        if c.is_empty() {
            return 0.0;
        }
        c.sort_by(f64::total_cmp);
        c[c.len() / 2]
    }
}

/// The oriented mask's response at `q`: the mean of the mask's samples on
/// the normal's side less the mean on the other (grey levels; a step edge
/// of contrast C across the line gives C).
fn response(img: &Gray, q: &Vec2, t: &Vec2, n: &Vec2, half: i32) -> f64 {
    let mut s = 0.0f32;
    for b in 1..=half {
        for a in -half..=half {
            let (a, b) = (a as f32, b as f32);
            let (tx, ty, nx, ny) = (t.x as f32, t.y as f32, n.x as f32, n.y as f32);
            let (x, y) = (q.x as f32 + a * tx, q.y as f32 + a * ty);
            s += img.sample(x + b * nx, y + b * ny) - img.sample(x - b * nx, y - b * ny);
        }
    }
    f64::from(s) / f64::from((2 * half + 1) * half)
}

/// A parabola's vertex through the response at `i` and its neighbours,
/// as an offset from `i` (within half a pixel).
fn peak_offset(r: &[f64], i: usize) -> f64 {
    let (a, b, c) = (r[i - 1].abs(), r[i].abs(), r[i + 1].abs());
    let denom = a - 2.0 * b + c;
    if a.is_finite() && c.is_finite() && denom < 0.0 {
        (0.5 * (a - c) / denom).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// A thin line (a dark or bright stroke, as drawn edges and wires are)
/// gives the step mask two opposite peaks a few pixels apart, its flanks:
/// when the peak at `i` has an opposite local peak within `reach + 1`
/// pixels at least half as strong, the stroke's center is where the
/// response crosses zero between them. Returns the first flank's response
/// (along the normal) and the crossing's offset from `i`.
fn ridge(r: &[f64], i: usize, reach: usize) -> Option<(f64, f64)> {
    let lo = i.saturating_sub(reach + 1).max(1);
    let hi = (i + reach + 1).min(r.len() - 2);
    let opposite = (lo..=hi)
        .filter(|&m| m != i && r[m] * r[i] < 0.0 && r[m].abs() >= 0.5 * r[i].abs())
        .filter(|&m| r[m].abs() >= r[m - 1].abs() && r[m].abs() >= r[m + 1].abs())
        .min_by_key(|&m| m.abs_diff(i))?;
    let (a, b) = (i.min(opposite), i.max(opposite));
    let cross = (a..b).find(|&m| r[m] * r[m + 1] <= 0.0)?;
    let x = cross as f64 + r[cross] / (r[cross] - r[cross + 1]);
    Some((r[a], x - i as f64))
}

/// The sites along every model line `pose` sees (`seen`, or all without
/// faces), each line's contrast continued from `last` (the previous
/// frame's sites, by line index) when given.
pub fn track(
    img: &Gray,
    model: &Model,
    k: &Intrinsics,
    pose: &Pose,
    seen: Option<&Visibility>,
    last: &[LineSites],
    o: &EdgeOptions,
) -> Vec<LineSites> {
    let half = (o.mask_size / 2).max(1) as i32;
    let border = f64::from(half) + 1.0;
    let (w, h) = (img.w as f64, img.h as f64);
    let mut out = Vec::new();
    for (li, l) in model.lines.iter().enumerate() {
        if seen.is_some_and(|s| !s.lines.get(li).copied().unwrap_or(true)) {
            continue;
        }
        let Some(projected) = k.visible_segment(pose, &l.a, &l.b, 2.0 * o.step) else { continue };
        let len = projected.length();
        let t = (projected.b - projected.a) / len;
        let n = Vec2::new(-t.y, t.x);
        let prev = last.iter().find(|s| s.line == li).map(LineSites::contrast).filter(|c| *c != 0.0);
        let mut ls = LineSites { line: li, projected, sites: Vec::new(), missed: 0 };
        let samples = (len / o.step).floor() as usize;
        for i in 0..samples {
            let from = projected.a + t * (o.step * (i as f64 + 0.5) + (len - o.step * samples as f64) / 2.0);
            let range = o.range as i32;
            let r: Vec<f64> = (-range - 1..=range + 1)
                .map(|j| {
                    let q = from + n * f64::from(j);
                    if q.x < border || q.y < border || q.x > w - 1.0 - border || q.y > h - 1.0 - border {
                        f64::NAN
                    } else {
                        response(img, &q, &t, &n, half)
                    }
                })
                .collect();
            let accept = |c: f64| {
                c.is_finite()
                    && c.abs() >= o.threshold
                    && prev.is_none_or(|p| {
                        c * p > 0.0 && c.abs() >= (1.0 - o.mu1) * p.abs() && c.abs() <= (1.0 + o.mu2) * p.abs()
                    })
            };
            // the strongest accepted response in range (index 0 and the last are its neighbours only)
            // (scored with a Gaussian of the offset, sigma half the range: of
            // two edges in range the one nearer the prediction wins unless
            // the farther is much the stronger)
            let score = |i: usize| {
                r[i].abs() * (-0.5 * ((i as f64 - f64::from(range) - 1.0) / (0.5 * f64::from(range))).powi(2)).exp()
            };
            let best = (1..r.len() - 1).filter(|&i| accept(r[i])).max_by(|&a, &b| score(a).total_cmp(&score(b)));
            let Some(bi) = best else {
                ls.missed += 1;
                continue;
            };
            let j = (bi as i32 - range - 1) as f64;
            let (at, contrast) = match ridge(&r, bi, half as usize) {
                // a thin line: the zero crossing between its two flanks,
                // its contrast the first flank's along the normal
                Some((first, x)) => (j + x, first),
                None => (j + peak_offset(&r, bi), r[bi]),
            };
            ls.sites.push(Site { uv: from + n * at, contrast, from });
        }
        out.push(ls);
    }
    out
}

/// A line's sites as measured segments for the pose problem: neighbouring
/// sites paired, so that every site is one end point of one segment (one
/// E_3 row) and a site caught by another edge spoils only its pair's
/// weight (pairing across the line would spread such sites over all of
/// its segments). E_1's and E_2's noise of a short segment's direction is
/// carried by their whitening.
pub fn segments(ls: &LineSites) -> Vec<Segment> {
    ls.sites.chunks_exact(2).map(|p| Segment::new(p[0].uv, p[1].uv)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Vec3;
    use crate::model::{ModelLine, Status};

    /// A dark square on a bright field, 60 grey levels apart, its left edge
    /// at x = 100.3 (anti-aliased): sites searched from a line 3 px off
    /// land within 0.1 px of the edge, with the contrast's sign; from 10 px
    /// off (beyond the range of 8) nothing is found; a contrast the last
    /// frame did not have (the opposite sign) is refused.
    #[test]
    fn sites_find_the_edge_along_the_normal() {
        let (w, h) = (200usize, 200usize);
        let mut img = Gray::new(w, h);
        for y in 0..h {
            for x in 0..w {
                // pixel x covers [x - 0.5, x + 0.5]: its dark share right of 100.3
                let dark = ((x as f64 + 0.5) - 100.3).clamp(0.0, 1.0);
                img.data[y * w + x] = (180.0 - 60.0 * dark) as f32;
            }
        }
        let k = Intrinsics::new(200.0, 200.0, 100.0, 100.0, 100.0, 100.0);
        let pose = Pose::identity();
        // a model line at x (image) = 100.3 + off, from y = 40 to 160, depth 1
        let line = |off: f64| {
            let x = (100.3 + off - 100.0) / 100.0;
            Model {
                lines: vec![ModelLine {
                    id: "e".into(),
                    a: Vec3::new(x, -0.6, 1.0),
                    b: Vec3::new(x, 0.6, 1.0),
                    cov: None,
                    cov6: None,
                    status: Status::Model,
                    n_views: 0,
                }],
                ..Model::default()
            }
        };
        let o = EdgeOptions::default();
        let found = track(&img, &line(3.0), &k, &pose, None, &[], &o);
        let s = &found[0];
        assert!(s.sites.len() >= 25 && s.missed == 0, "{} sites, {} missed", s.sites.len(), s.missed);
        for site in &s.sites {
            assert!((site.uv.x - 100.3).abs() < 0.1, "site at {:?}", site.uv);
            assert!(site.contrast.abs() > 50.0, "contrast {}", site.contrast);
        }
        assert!(track(&img, &line(10.0), &k, &pose, None, &[], &o)[0].sites.is_empty());
        let mut flipped = found.clone();
        flipped[0].sites.iter_mut().for_each(|s| s.contrast = -s.contrast);
        assert!(track(&img, &line(3.0), &k, &pose, None, &flipped, &o)[0].sites.is_empty());
        // a dark stroke 2 px wide centred at x = 60.5: sites at its center
        let mut stroke = Gray::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let dark = if (59..=60).contains(&x) { 1.0 } else { 0.0 };
                stroke.data[y * w + x] = (200.0 - 120.0 * dark) as f32;
            }
        }
        let at = |x: f64| {
            let mut m = line(0.0);
            m.lines[0].a.x = (x - 100.0) / 100.0;
            m.lines[0].b.x = (x - 100.0) / 100.0;
            m
        };
        for off in [-3.0, 0.4, 2.5] {
            let s = &track(&stroke, &at(59.5 + off), &k, &pose, None, &[], &o)[0];
            assert!(s.sites.len() >= 25, "{} sites", s.sites.len());
            for site in &s.sites {
                assert!((site.uv.x - 59.5).abs() < 0.1, "stroke site at {:?} (from {off} px off)", site.uv);
            }
        }
        // segments pair neighbouring sites: each site once, a step apart
        let segs = segments(s);
        assert_eq!(segs.len(), s.sites.len() / 2);
        assert!(segs.iter().all(|g| (g.length() - o.step).abs() < 0.5), "{segs:?}");
    }

    /// The rendered box (synth's frames, 1 px noise, textured sides) from
    /// its true poses, the lines its mesh lets each pose see: at least 90 %
    /// of the samples find a site, the sites' median distance from the true
    /// projected lines is under 0.25 px, and 95 % lie within 1.5 px (the
    /// rest caught by a texture edge or a neighbouring line within the
    /// range: the robust estimators' share). Measured when written: every
    /// sample found a site, median 0.16 px, 99.0 % within 1.5 px (seed 5,
    /// not tuned on: 0.15 px, 97.4 %). Frames 0, 7 and 14 (the box turned
    /// 0, 25 and 50 degrees).
    #[test]
    fn sites_on_the_rendered_box_lie_on_its_edges() {
        let scene = crate::research::synth::scene("box", 15, 3).unwrap();
        let syn = crate::research::synth::synthesize(
            &scene,
            &crate::research::synth::SynthOptions { frames: 15, seed: 3, ..Default::default() },
        );
        let m = &syn.sequence.model;
        let h = crate::model::visibility::Holders::of(m);
        let (mut d, mut samples) = (Vec::new(), 0);
        for f in [0, 7, 14] {
            let img = Gray::from_image(&image::DynamicImage::ImageLuma8(syn.images[f].clone()));
            let pose = scene.poses[f];
            let v = crate::model::visibility::visible(m, &h, &scene.camera, &pose, (Default::default(), 0.0), None);
            for ls in track(&img, m, &scene.camera, &pose, Some(&v), &[], &EdgeOptions::default()) {
                let l = &m.lines[ls.line];
                let pl = scene.camera.k_inv().transpose() * pose.transform(&l.a).cross(&pose.transform(&l.b));
                let line = crate::geometry::ImageLine::from_homogeneous(pl).unwrap();
                samples += ls.sites.len() + ls.missed;
                d.extend(ls.sites.iter().map(|s| line.distance(&s.uv).abs()));
            }
        }
        d.sort_by(f64::total_cmp);
        let within = d.iter().filter(|x| **x < 1.5).count() as f64 / d.len() as f64;
        assert!(d.len() as f64 >= 0.9 * samples as f64, "{} sites of {samples} samples", d.len());
        assert!(d[d.len() / 2] < 0.25, "median {:.3} px", d[d.len() / 2]);
        assert!(within >= 0.95, "{:.1} % within 1.5 px", 100.0 * within);
    }
}
