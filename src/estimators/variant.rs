//! The named estimators of chapters 2 and 3 (and the modern consensus
//! baseline `msac*`): which error models each uses and how it treats outliers.

use super::residuals::{LineModel, PointModel};
use crate::error::Invalid;
use std::fmt;
use std::str::FromStr;

/// The robust losses of the M-estimators (their types are in [`super::robust`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LossKind {
    Tukey,
    Huber,
}

/// The estimators of chapters 2 and 3, named as in the thesis (and the
/// modern consensus baseline `msac*`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Variant {
    /// Rotation from E_R (eq. 2.30), then translation from E_1 (eq. 2.31).
    RThenT,
    /// Points by E_p1 (eq. 2.34), lines by E_1 (eq. 2.31), jointly.
    RAndT,
    /// Lines by E_2 (eq. 2.32): model end points to the infinite image line.
    RAndTImg,
    /// Lines by E_3 (eq. 2.33): image end points to the infinite projected model line.
    RAndTMod,
    /// Tukey's biweight (eqs. 3.4, 3.7) by IRLS on E_2 (section 3.3.1).
    TukWts,
    /// Tukey's biweight on E_3.
    TukeyMod,
    /// Huber's minimax (eq. 3.3) on E_2.
    HuberImg,
    /// Huber's minimax on E_3.
    HuberMod,
    /// Least median of squares (section 3.4) over E_p1 (points).
    MedRAndT,
    /// Least median of squares over E_2 (eq. 3.11).
    MedRAndTImg,
    /// Least median of squares over E_3 (eq. 3.14).
    MedRAndTMod,
    /// MSAC with local optimization over E_p1, as PoseLib and COLMAP do.
    Msac,
    /// MSAC over E_2.
    MsacImg,
    /// MSAC over E_3.
    MsacMod,
}

/// How a variant treats outliers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    LeastSquares,
    /// Iteratively reweighted least squares with this loss.
    MEstimator(LossKind),
    LeastMedian,
    Msac,
}

impl Variant {
    pub const ALL: [Variant; 14] = [
        Variant::RThenT,
        Variant::RAndT,
        Variant::RAndTImg,
        Variant::RAndTMod,
        Variant::TukWts,
        Variant::TukeyMod,
        Variant::HuberImg,
        Variant::HuberMod,
        Variant::MedRAndT,
        Variant::MedRAndTImg,
        Variant::MedRAndTMod,
        Variant::Msac,
        Variant::MsacImg,
        Variant::MsacMod,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Variant::RThenT => "r_then_t",
            Variant::RAndT => "r_and_t",
            Variant::RAndTImg => "r_and_t_img",
            Variant::RAndTMod => "r_and_t_mod",
            Variant::TukWts => "tuk_wts",
            Variant::TukeyMod => "tukey_mod",
            Variant::HuberImg => "huber_img",
            Variant::HuberMod => "huber_mod",
            Variant::MedRAndT => "med_r_and_t",
            Variant::MedRAndTImg => "med_r_and_t_img",
            Variant::MedRAndTMod => "med_r_and_t_mod",
            Variant::Msac => "msac",
            Variant::MsacImg => "msac_img",
            Variant::MsacMod => "msac_mod",
        }
    }

    /// The least-squares variant whose error models this one uses.
    pub fn base(self) -> Variant {
        use Variant::*;
        match self {
            RThenT | RAndT | RAndTImg | RAndTMod => self,
            TukWts | HuberImg | MedRAndTImg | MsacImg => RAndTImg,
            TukeyMod | HuberMod | MedRAndTMod | MsacMod => RAndTMod,
            MedRAndT | Msac => RAndT,
        }
    }

    pub fn method(self) -> Method {
        use Variant::*;
        match self {
            RThenT | RAndT | RAndTImg | RAndTMod => Method::LeastSquares,
            TukWts | TukeyMod => Method::MEstimator(LossKind::Tukey),
            HuberImg | HuberMod => Method::MEstimator(LossKind::Huber),
            MedRAndT | MedRAndTImg | MedRAndTMod => Method::LeastMedian,
            Msac | MsacImg | MsacMod => Method::Msac,
        }
    }

    /// The error models of the joint solve (for `r_then_t`, of its covariance).
    pub fn models(self) -> (PointModel, LineModel) {
        match self.base() {
            Variant::RThenT => (PointModel::E1, LineModel::E1),
            Variant::RAndT => (PointModel::Ep1, LineModel::E1),
            Variant::RAndTImg => (PointModel::Ep1, LineModel::E2),
            _ => (PointModel::Ep1, LineModel::E3),
        }
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Variant {
    type Err = Invalid;
    fn from_str(s: &str) -> Result<Self, Invalid> {
        Variant::ALL.into_iter().find(|v| v.name() == s).ok_or_else(|| {
            let names: Vec<_> = Variant::ALL.iter().map(|v| v.name()).collect();
            Invalid(format!("unknown variant '{s}' (expected one of: {})", names.join(", ")))
        })
    }
}
