//! Robust least squares, shared by the reconstruction's pose refinements, its bundle adjustment
//! and the matcher's Gauss–Newton: one set of loss kernels, the robust scale they are set by,
//! and the damped (Levenberg–Marquardt) step of the small fixed-size problems.

use nalgebra::{SMatrix, SVector};

/// A robust loss `ρ` of a squared error `s` at scale `c`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobustLoss {
    /// Plain least squares, `ρ = s`.
    Squared,
    /// `ρ = s` for `√s ≤ c`, `2c√s − c²` beyond.
    Huber,
    /// `ρ = c² ln(1 + s/c²)`.
    Cauchy,
}

impl RobustLoss {
    /// The loss `ρ(s)` and the IRLS weight `ρ'(s)` of a squared error `s` at scale `c`.
    pub fn eval(self, s: f64, c: f64) -> (f64, f64) {
        let c2 = c * c;
        match self {
            RobustLoss::Squared => (s, 1.0),
            RobustLoss::Huber if s <= c2 => (s, 1.0),
            RobustLoss::Huber => {
                let r = s.sqrt();
                (2.0 * c * r - c2, c / r)
            }
            RobustLoss::Cauchy => (c2 * (s / c2).ln_1p(), 1.0 / (1.0 + s / c2)),
        }
    }

    pub fn weight(self, s: f64, c: f64) -> f64 {
        self.eval(s, c).1
    }
}

/// Huber's tuning constant (95 % efficiency on Gaussian noise) and Cauchy's.
pub const HUBER_K: f64 = 1.345;
pub const CAUCHY_K: f64 = 2.385;

/// A robust loss's scale from residual magnitudes: `k · 1.4826 · median` (1.4826 · median is
/// the standard deviation of Gaussian residuals), at least 1e-9; `None` when there are none.
pub fn scale(mut magnitudes: Vec<f64>, k: f64) -> Option<f64> {
    if magnitudes.is_empty() {
        return None;
    }
    let mid = magnitudes.len() / 2;
    let median = *magnitudes.select_nth_unstable_by(mid, f64::total_cmp).1;
    Some((k * 1.4826 * median).max(1e-9))
}

/// One Levenberg–Marquardt step on the normal equations `h δ = −g` with Marquardt's damping
/// `h + λ·diag(h)`: λ grows ×10 while the damped system has no Cholesky factor or `take`
/// refuses the step (10 tries at most), and shrinks ×0.1 (to ≥ 1e-12) when `take` returns the
/// candidate the step gives. Returns that candidate and the step's norm.
pub fn damped_step<const N: usize, T>(
    h: &SMatrix<f64, N, N>,
    g: &SVector<f64, N>,
    lambda: &mut f64,
    mut take: impl FnMut(&SVector<f64, N>) -> Option<T>,
) -> Option<(T, f64)> {
    for _ in 0..10 {
        let damped = h + SMatrix::<f64, N, N>::from_diagonal(&h.diagonal()) * *lambda;
        let Some(delta) = damped.cholesky().map(|ch| -ch.solve(g)) else {
            *lambda *= 10.0;
            continue;
        };
        if let Some(t) = take(&delta) {
            *lambda = (*lambda * 0.1).max(1e-12);
            return Some((t, delta.norm()));
        }
        *lambda *= 10.0;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    #[test]
    fn kernels_weigh_outliers_down_and_agree_with_least_squares_inside() {
        assert_eq!(RobustLoss::Squared.eval(9.0, 1.0), (9.0, 1.0));
        assert_eq!(RobustLoss::Huber.eval(0.25, 1.0), (0.25, 1.0));
        let (rho, w) = RobustLoss::Huber.eval(9.0, 1.0);
        assert!((rho - 5.0).abs() < 1e-12 && (w - 1.0 / 3.0).abs() < 1e-12);
        let (rho, w) = RobustLoss::Cauchy.eval(1.0, 1.0);
        assert!((rho - 2f64.ln()).abs() < 1e-12 && (w - 0.5).abs() < 1e-12);
    }

    #[test]
    fn the_scale_is_the_median_scaled_and_never_zero() {
        let s = scale(vec![3.0, 1.0, 2.0], HUBER_K).unwrap();
        assert!((s - HUBER_K * 1.4826 * 2.0).abs() < 1e-12);
        assert_eq!(scale(vec![0.0; 4], CAUCHY_K), Some(1e-9));
        assert_eq!(scale(Vec::new(), HUBER_K), None);
    }

    #[test]
    fn a_damped_step_minimises_a_quadratic_and_grows_lambda_on_refusal() {
        // f(x) = |x − (1, 2)|²: h = 2I, g = −2·(1, 2) at x = 0.
        let h = Matrix2::identity() * 2.0;
        let g = Vector2::new(-2.0, -4.0);
        let mut lambda = 1e-3;
        let (x, norm) = damped_step(&h, &g, &mut lambda, |d| Some(*d)).unwrap();
        assert!((x - Vector2::new(1.0, 2.0)).norm() < 1e-2 && norm > 2.2);
        assert!((lambda - 1e-4).abs() < 1e-15);
        let mut tries = 0;
        let none: Option<((), f64)> = damped_step(&h, &g, &mut lambda, |_| {
            tries += 1;
            None
        });
        assert!(none.is_none() && tries == 10 && lambda > 1e5);
    }
}
