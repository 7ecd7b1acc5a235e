//! The paper's filters, as it writes them (X. Ji 2015; docs/estimation.md section 3).
//!
//! `var(x_i)` in eq 20 is the per-sample variance of gyro i; here it comes from the noise
//! model (the paper computed it from its static record): `v_i = R[i][i]`. `var(x)` of the
//! array mean is `1' R 1 / N^2`.

use super::kalman::{Kf, Model};
use super::steady::{Frozen, Watch};
use super::{ArrayNoise, Estimate, Estimator};
use nalgebra::{DMatrix, DVector};

/// The eq 20 matrix over the gyros: `v_i` on the diagonal, `rho sqrt(v_i v_j)` off it.
fn rho_matrix(v: &[f64], rho: f64) -> DMatrix<f64> {
    let n = v.len();
    DMatrix::from_fn(n, n, |i, j| {
        if i == j {
            v[i]
        } else {
            rho * (v[i] * v[j]).sqrt()
        }
    })
}

fn variances(noise: &ArrayNoise) -> (Vec<f64>, f64) {
    let n = noise.n();
    let v: Vec<f64> = (0..n).map(|i| noise.white_cov_dps2[(i, i)]).collect();
    let var_mean = noise.white_cov_dps2.sum() / (n * n) as f64;
    (v, var_mean)
}

/// Static array filter, eq 8-11 and 20: state `X = [b_1 .. b_N, omega]`, `Phi = I`,
/// `Gamma = T I` (so the process noise per step is `T^2 Q`), `H = [I_N | 1]`,
/// `Q = blockdiag(Q_b, q_w)` with `Q_b` of eq 20 and `q_w = 1e-4 var(mean)`,
/// `R = diag(var(x_i))`, `X_0 = 0`. The paper gives no `P_0`; here `P_0 = Q` (unscaled).
/// Standard (not Joseph) covariance update, as the paper writes its filter.
///
/// The filter is time-invariant: once its gain converged it is frozen (as `PaperDynamic`).
pub struct PaperStatic {
    kf: Stage,
    out: Estimate,
    failed: bool,
}

impl PaperStatic {
    /// The filter with assumed correlation `rho` (eq 20); fails when a gyro has no noise
    /// (R must be positive definite).
    pub fn new(noise: &ArrayNoise, rho: f64) -> Result<PaperStatic, super::EstimateError> {
        let n = noise.n();
        let t = noise.dt_s;
        let (v, var_mean) = variances(noise);
        let mut q = DMatrix::zeros(n + 1, n + 1);
        q.view_mut((0, 0), (n, n)).copy_from(&rho_matrix(&v, rho));
        q[(n, n)] = 1e-4 * var_mean;
        let mut h = DMatrix::zeros(n, n + 1);
        for i in 0..n {
            h[(i, i)] = 1.0;
            h[(i, n)] = 1.0;
        }
        let model = Model {
            f: DMatrix::identity(n + 1, n + 1),
            q: &q * (t * t),
            h,
            r: DMatrix::from_diagonal(&DVector::from_vec(v)),
        };
        let mut kf = Kf::new(model, DVector::zeros(n + 1), q)?;
        kf.joseph = false;
        Ok(PaperStatic {
            kf: Stage::new(kf),
            out: Estimate {
                drift_dps: vec![0.0; n],
                drift_sigma_dps: vec![0.0; n],
                ..Estimate::default()
            },
            failed: false,
        })
    }
}

impl PaperStatic {
    /// The same filter, never frozen (the reference the steady state is tested against).
    pub fn time_varying(mut self) -> PaperStatic {
        self.kf.freeze = false;
        self
    }

    /// True once the gain is frozen.
    pub fn is_steady(&self) -> bool {
        self.kf.frozen.is_some()
    }
}

impl Estimator for PaperStatic {
    fn name(&self) -> &'static str {
        "paper-static"
    }
    fn update(&mut self, _t_s: f64, rates_dps: &[f64]) -> &Estimate {
        if self.failed {
            return &self.out;
        }
        match self.kf.step(rates_dps) {
            Some(nis) => {
                let n = rates_dps.len();
                self.out.rate_dps = self.kf.x(n);
                self.out.rate_sigma_dps = self.kf.sigma(n);
                for i in 0..n {
                    self.out.drift_dps[i] = self.kf.x(i);
                    self.out.drift_sigma_dps[i] = self.kf.sigma(i);
                }
                self.out.nis = Some(nis);
            }
            None => {
                // As written the filter can diverge (indefinite Q at some rho): say so
                // with NaN rather than inventing a number.
                self.failed = true;
                self.out.rate_dps = f64::NAN;
                self.out.rate_sigma_dps = f64::NAN;
                self.out.nis = None;
            }
        }
        &self.out
    }
}

/// Dynamic drift identifier (eq 12-16) followed by the curve-motion smoother (eq 17-19).
///
/// Difference filter: state `d = [d_1 .. d_N]`, `d_i = b_i + n_i` (drift plus noise),
/// `Phi = Gamma = I`, `W ~ Q_b` of eq 20. Measurements are differences `x_{i+1} - x_i =
/// d_{i+1} - d_i`: the N - 1 consecutive ones. The paper's N = 3 matrix has a third row
/// `x_3 - x_1` that is the sum of the first two (rank 2): it adds no information and makes
/// the innovation covariance singular, so it is left out; for any N the N - 1 consecutive
/// differences are a basis of all pairwise ones. `V = D W` as the paper writes, so
/// `R = D Q_b D'`. The common mode of `d` is not observable from differences and stays at its
/// prior (docs/estimation.md section 4).
///
/// Then `omega_i = x_i - d_i` (eq 16); their mean feeds the smoother: state
/// `[phi, omega, alpha]`, `Phi` of eq 19, `Gamma = [0, 0, T]'`, `H = [0 1 0]`, jerk variance
/// per step `jerk_psd / T`, `R` = variance of the recovered mean rate.
///
/// Both filters are time-invariant, so their gains converge; once one has (`steady::Watch`)
/// its gain is frozen, the same filter to 1e-9 at a fraction of the cost. The difference
/// filter's covariance keeps growing in its unobservable common mode: the frozen filter
/// carries that growth on (`P(k) = p0 + k dp`), so the drift sigmas stay honest.
pub struct PaperDynamic {
    diff: Stage,
    smooth: Stage,
    z: Vec<f64>,
    out: Estimate,
}

/// A filter that runs time-varying until its gain converges, then frozen.
struct Stage {
    kf: Kf,
    watch: Watch,
    frozen: Option<Frozen>,
    freeze: bool,
}

impl Stage {
    fn new(kf: Kf) -> Stage {
        Stage {
            kf,
            watch: Watch::new(&[]),
            frozen: None,
            freeze: true,
        }
    }

    /// Predict and update with `y`; the NIS, or None when the covariance broke down.
    #[inline]
    fn step(&mut self, y: &[f64]) -> Option<f64> {
        if let Some(f) = &mut self.frozen {
            return Some(f.step(y));
        }
        self.kf.predict();
        let nis = self.kf.update(y).ok();
        if nis.is_some() && self.freeze {
            self.frozen = self.watch.observe(&self.kf);
        }
        nis
    }

    #[inline]
    fn x(&self, i: usize) -> f64 {
        match &self.frozen {
            Some(f) => f.x()[i],
            None => self.kf.x[i],
        }
    }

    #[inline]
    fn sigma(&self, i: usize) -> f64 {
        match &self.frozen {
            Some(f) => f.var(i).sqrt(),
            None => self.kf.p[(i, i)].max(0.0).sqrt(),
        }
    }
}

impl PaperDynamic {
    /// The filter pair with assumed correlation `rho` and motion jerk PSD `jerk_psd`
    /// ((deg/s^3)^2/Hz); needs N >= 2.
    pub fn new(
        noise: &ArrayNoise,
        rho: f64,
        jerk_psd: f64,
    ) -> Result<PaperDynamic, super::EstimateError> {
        let n = noise.n();
        if n < 2 {
            return Err("paper-dynamic needs at least 2 gyros".into());
        }
        let t = noise.dt_s;
        let (v, var_mean) = variances(noise);
        let qb = rho_matrix(&v, rho);
        let mut d = DMatrix::zeros(n - 1, n);
        for i in 0..n - 1 {
            d[(i, i)] = -1.0;
            d[(i, i + 1)] = 1.0;
        }
        let r = &d * &qb * d.transpose();
        let diff = Kf::new(
            Model {
                f: DMatrix::identity(n, n),
                q: qb.clone(),
                h: d,
                r,
            },
            DVector::zeros(n),
            qb,
        )?;
        let f = DMatrix::from_row_slice(3, 3, &[1.0, t, t * t / 2.0, 0.0, 1.0, t, 0.0, 0.0, 1.0]);
        let mut q = DMatrix::zeros(3, 3);
        q[(2, 2)] = t * t * jerk_psd / t;
        let smooth = Kf::new(
            Model {
                f,
                q,
                h: DMatrix::from_row_slice(1, 3, &[0.0, 1.0, 0.0]),
                r: DMatrix::from_element(1, 1, var_mean),
            },
            DVector::zeros(3),
            DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 1e4, 1e6])),
        )?;
        let (mut diff, mut smooth) = (diff, smooth);
        diff.joseph = false;
        smooth.joseph = false;
        Ok(PaperDynamic {
            diff: Stage::new(diff),
            smooth: Stage::new(smooth),
            z: vec![0.0; n - 1],
            out: Estimate {
                drift_dps: vec![0.0; n],
                drift_sigma_dps: vec![0.0; n],
                ..Estimate::default()
            },
        })
    }
}

impl PaperDynamic {
    /// The same filters, never frozen (the reference the steady state is tested against).
    pub fn time_varying(mut self) -> PaperDynamic {
        self.diff.freeze = false;
        self.smooth.freeze = false;
        self
    }

    /// True once both gains are frozen.
    pub fn is_steady(&self) -> bool {
        self.diff.frozen.is_some() && self.smooth.frozen.is_some()
    }
}

impl Estimator for PaperDynamic {
    fn name(&self) -> &'static str {
        "paper-dynamic"
    }
    fn update(&mut self, _t_s: f64, rates_dps: &[f64]) -> &Estimate {
        let n = rates_dps.len();
        for i in 0..n - 1 {
            self.z[i] = rates_dps[i + 1] - rates_dps[i];
        }
        let nis_d = self.diff.step(&self.z);
        let recovered: f64 = (0..n).map(|i| rates_dps[i] - self.diff.x(i)).sum::<f64>() / n as f64;
        let nis_s = self.smooth.step(&[recovered]);
        self.out.rate_dps = self.smooth.x(1);
        self.out.rate_sigma_dps = self.smooth.sigma(1);
        for i in 0..n {
            self.out.drift_dps[i] = self.diff.x(i);
            self.out.drift_sigma_dps[i] = self.diff.sigma(i);
        }
        self.out.nis = match (nis_d, nis_s) {
            (Some(a), Some(b)) => Some(a + b),
            _ => None,
        };
        &self.out
    }
}
