//! Robust least squares, shared by the reconstruction's pose refinements, its bundle adjustment
//! and the matcher's Gauss–Newton: one set of loss kernels, the robust scale they are set by,
//! one Levenberg–Marquardt damping schedule and one damped solve of the small problems'
//! normal equations (bundle adjustment solves its sparse one by the Schur complement).

use nalgebra::{SMatrix, SVector};

/// A robust loss `ρ` of a squared error `s = e²` at scale `c`, in the ½ convention: least
/// squares is `ρ = ½s`, so `Σρ` is the cost whose Gauss–Newton step is `(Σ w JᵀJ) δ = −Σ w Jᵀr`.
/// Residuals normalised by their scale take `c = 1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobustLoss {
    /// Plain least squares, `ρ = ½s`.
    Squared,
    /// `ρ = ½e²` for `e ≤ c`, `c(e − ½c)` beyond.
    Huber,
    /// `ρ = ½c² ln(1 + s/c²)`.
    Cauchy,
}

impl RobustLoss {
    /// The loss `ρ(s)` of a squared error `s` at scale `c`.
    pub fn loss(self, s: f64, c: f64) -> f64 {
        match self {
            RobustLoss::Squared => 0.5 * s,
            RobustLoss::Huber => {
                let e = s.sqrt();
                if e <= c {
                    0.5 * e * e
                } else {
                    c * (e - 0.5 * c)
                }
            }
            RobustLoss::Cauchy => {
                let c2 = c * c;
                0.5 * (c2 * (s / c2).ln_1p())
            }
        }
    }

    /// The IRLS weight `2ρ'(s)` of a squared error `s` at scale `c` (1 for least squares).
    pub fn weight(self, s: f64, c: f64) -> f64 {
        match self {
            RobustLoss::Squared => 1.0,
            RobustLoss::Huber => {
                let e = s.sqrt();
                if e <= c { 1.0 } else { c / e }
            }
            RobustLoss::Cauchy => 1.0 / (1.0 + s / (c * c)),
        }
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

/// Levenberg–Marquardt's damping λ and the rule that moves it: one schedule for every
/// least-squares problem here.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Damping {
    pub lambda: f64,
    nu: f64,
    rule: DampingRule,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum DampingRule {
    /// ×10 on a refused step, ×0.1 (to ≥ 1e-12) on a taken one.
    Marquardt,
    /// Nielsen's: λ·max(1/3, 1 − (2ρ − 1)³) on a step taken with gain ratio ρ, λ·ν with ν
    /// doubling on each refusal in a row.
    Nielsen,
}

impl Damping {
    /// Marquardt's rule, for the small problems whose cost alone decides a step.
    pub fn marquardt(lambda: f64) -> Self {
        Self {
            lambda,
            nu: 2.0,
            rule: DampingRule::Marquardt,
        }
    }

    /// Nielsen's rule, for problems that predict each step's gain (bundle adjustment).
    pub fn nielsen(lambda: f64) -> Self {
        Self {
            lambda,
            nu: 2.0,
            rule: DampingRule::Nielsen,
        }
    }

    /// A step was taken; `gain` is its actual over its predicted decrease (Nielsen's rule).
    pub fn taken(&mut self, gain: f64) {
        match self.rule {
            DampingRule::Marquardt => self.lambda = (self.lambda * 0.1).max(1e-12),
            DampingRule::Nielsen => {
                self.lambda *= (1.0 - (2.0 * gain - 1.0).powi(3)).max(1.0 / 3.0);
                self.nu = 2.0;
            }
        }
    }

    /// A step was refused, or its system had no solution.
    pub fn refused(&mut self) {
        match self.rule {
            DampingRule::Marquardt => self.lambda *= 10.0,
            DampingRule::Nielsen => (self.lambda, self.nu) = (self.lambda * self.nu, self.nu * 2.0),
        }
    }
}

/// Solves the damped normal equations `(h + λ·diag(h)) δ = −g` by Cholesky; `None` when they
/// have no factor or the step is not finite.
pub fn solve_damped<const N: usize>(
    h: &SMatrix<f64, N, N>,
    g: &SVector<f64, N>,
    lambda: f64,
) -> Option<SVector<f64, N>> {
    let damped = h + SMatrix::<f64, N, N>::from_diagonal(&h.diagonal()) * lambda;
    let delta = -damped.cholesky()?.solve(g);
    delta.iter().all(|v| v.is_finite()).then_some(delta)
}

/// One Levenberg–Marquardt step of a small problem: [`solve_damped`] under `damping` until
/// `take` accepts the candidate a step gives (10 tries at most, each refusal or unsolvable
/// system growing λ). Returns that candidate and the step's norm.
pub fn damped_step<const N: usize, T>(
    h: &SMatrix<f64, N, N>,
    g: &SVector<f64, N>,
    damping: &mut Damping,
    mut take: impl FnMut(&SVector<f64, N>) -> Option<T>,
) -> Option<(T, f64)> {
    for _ in 0..10 {
        if let Some(delta) = solve_damped(h, g, damping.lambda)
            && let Some(t) = take(&delta)
        {
            damping.taken(1.0);
            return Some((t, delta.norm()));
        }
        damping.refused();
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    #[test]
    fn kernels_weigh_outliers_down_and_agree_with_least_squares_inside() {
        let l = |k: RobustLoss, s| (k.loss(s, 1.0), k.weight(s, 1.0));
        assert_eq!(l(RobustLoss::Squared, 9.0), (4.5, 1.0));
        assert_eq!(l(RobustLoss::Huber, 0.25), (0.125, 1.0));
        let (rho, w) = l(RobustLoss::Huber, 9.0);
        assert!((rho - 2.5).abs() < 1e-12 && (w - 1.0 / 3.0).abs() < 1e-12);
        let (rho, w) = l(RobustLoss::Cauchy, 1.0);
        assert!((rho - 0.5 * 2f64.ln()).abs() < 1e-12 && (w - 0.5).abs() < 1e-12);
        // The weight is the loss's slope: 2ρ'(s), by central differences.
        for k in [RobustLoss::Squared, RobustLoss::Huber, RobustLoss::Cauchy] {
            for s in [0.3, 2.0, 7.0] {
                let slope = (k.loss(s + 1e-6, 1.5) - k.loss(s - 1e-6, 1.5)) / 2e-6;
                assert!(
                    (2.0 * slope - k.weight(s, 1.5)).abs() < 1e-6,
                    "{k:?} at {s}"
                );
            }
        }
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
        let mut damping = Damping::marquardt(1e-3);
        let (x, norm) = damped_step(&h, &g, &mut damping, |d| Some(*d)).unwrap();
        assert!((x - Vector2::new(1.0, 2.0)).norm() < 1e-2 && norm > 2.2);
        assert!((damping.lambda - 1e-4).abs() < 1e-15);
        let mut tries = 0;
        let none: Option<((), f64)> = damped_step(&h, &g, &mut damping, |_| {
            tries += 1;
            None
        });
        assert!(none.is_none() && tries == 10 && damping.lambda > 1e5);
    }

    #[test]
    fn nielsen_damping_shrinks_on_good_steps_and_doubles_its_growth_on_refusals() {
        let mut d = Damping::nielsen(1.0);
        d.taken(1.0);
        assert!((d.lambda - 1.0 / 3.0).abs() < 1e-15);
        d.taken(0.0);
        assert!((d.lambda - 2.0 / 3.0).abs() < 1e-15);
        d.refused();
        d.refused();
        assert!((d.lambda - 2.0 / 3.0 * 2.0 * 4.0).abs() < 1e-12);
        d.taken(0.5);
        d.refused();
        assert!((d.lambda - 2.0 / 3.0 * 8.0 * 2.0).abs() < 1e-12);
    }

    #[test]
    fn a_damped_solve_refuses_a_singular_system() {
        let g = Vector2::new(1.0, 1.0);
        assert!(solve_damped(&Matrix2::new(1.0, 0.0, 0.0, 0.0), &g, 1e-6).is_none());
        let x = solve_damped(&Matrix2::identity(), &g, 1.0).unwrap();
        assert!((x - Vector2::new(-0.5, -0.5)).norm() < 1e-15);
    }
}
