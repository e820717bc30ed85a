//! The research code: the thesis' experiments and tables
//! ([`experiments`]), chapter 5's camera-error sensitivity
//! ([`sensitivity`]), and the synthetic scenes and sequences the tests and
//! experiments run on ([`synth`], [`scenes`]).

pub mod experiments;
pub mod scenes;
pub mod sensitivity;
pub mod synth;

/// Table cells: each value right-aligned in `width` with `prec` decimals.
pub fn cells(v: &[f64], width: usize, prec: usize) -> String {
    v.iter().map(|x| format!("{:>width$.prec$}", x)).collect::<Vec<_>>().join("")
}

/// A CSV number: finite values only (the results never hold NaN).
pub fn num(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.6}")
    } else {
        String::new()
    }
}
