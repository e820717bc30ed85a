//! The rows every error model linearizes into, and their normal equations:
//! what the residuals, the fused point block and the solver share (a module
//! of its own so that none of the three imports another in a circle).

use crate::geometry::{Mat6, Vec6};
use nalgebra::RowVector6;

/// One linearized scalar residual with its weight and the observation it belongs to.
#[derive(Clone, Copy, Debug)]
pub struct Row {
    pub r: f64,
    pub j: RowVector6<f64>,
    pub w: f64,
    pub obs: usize,
}

/// The point is behind the camera (or on its plane): the model cannot be evaluated.
#[derive(Clone, Copy, Debug)]
pub struct Behind {
    pub obs: usize,
}

/// Normal equations of the rows: `A = sum w J^T J`, `g = sum w J^T r`, `E = sum w r^2`
/// (the upper triangle accumulated, then mirrored).
pub fn accumulate(rows: &[Row]) -> (Mat6, Vec6, f64) {
    let mut a = Mat6::zeros();
    let mut g = Vec6::zeros();
    let mut e = 0.0;
    for row in rows {
        let wj = row.j * row.w;
        for c in 0..6 {
            for r in 0..=c {
                a[(r, c)] += wj[r] * row.j[c];
            }
            g[c] += wj[c] * row.r;
        }
        e += row.w * row.r * row.r;
    }
    for c in 0..6 {
        for r in (c + 1)..6 {
            a[(r, c)] = a[(c, r)];
        }
    }
    (a, g, e)
}
