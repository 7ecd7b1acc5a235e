//! Linear Kalman filter without allocation per step.
//!
//! Notation: state x (n), covariance P (n x n), transition F, process noise Q, measurement
//! y (m) = H x + v, v ~ N(0, R). The measurement is whitened once at construction with the
//! Cholesky factor of R (`R = L L'`, `Hw = L^-1 H`), then each step applies one scalar
//! Joseph-form update per whitened row: `P = (I - k h) P (I - k h)' + k k'`. This is the
//! batch Joseph update, exactly, and far better conditioned when the prior is much wider
//! than the noise (where a batch update through `S^-1` loses the covariance to cancellation
//! and diverges). The NIS is the sum of the squared normalised sequential innovations,
//! which equals the batch `nu' S^-1 nu`.

use nalgebra::{DMatrix, DVector};

/// A linear Gaussian model.
#[derive(Debug, Clone)]
pub struct Model {
    /// Transition.
    pub f: DMatrix<f64>,
    /// Process noise covariance per step.
    pub q: DMatrix<f64>,
    /// Measurement matrix.
    pub h: DMatrix<f64>,
    /// Measurement noise covariance.
    pub r: DMatrix<f64>,
}

/// A measurement model prepared for sequential updates.
#[derive(Debug, Clone)]
pub struct Meas {
    /// H.
    pub h: DMatrix<f64>,
    /// R.
    pub r: DMatrix<f64>,
    /// Lower Cholesky factor of R.
    l: DMatrix<f64>,
    /// L^-1 H.
    hw: DMatrix<f64>,
    /// R is diagonal (whitening is a division).
    diagonal: bool,
}

impl Meas {
    /// Prepares `h`, `r`; fails when R is not positive definite.
    pub fn new(h: DMatrix<f64>, r: DMatrix<f64>) -> Result<Meas, String> {
        let l = r
            .clone()
            .cholesky()
            .ok_or("measurement noise covariance is not positive definite")?
            .l();
        let hw = l
            .solve_lower_triangular(&h)
            .ok_or("measurement noise covariance is singular")?;
        let m = r.nrows();
        let diagonal = (0..m).all(|i| (0..m).all(|j| i == j || r[(i, j)] == 0.0));
        Ok(Meas {
            h,
            r,
            l,
            hw,
            diagonal,
        })
    }
}

/// Filter state and its workspace.
#[derive(Debug, Clone)]
pub struct Kf {
    /// Transition and process noise (H and R are in `meas`).
    pub f: DMatrix<f64>,
    /// Process noise covariance per step.
    pub q: DMatrix<f64>,
    /// The main measurement.
    pub meas: Meas,
    /// An alternative measurement (e.g. with a zero-rate pseudo-measurement).
    pub alt: Option<Meas>,
    /// State estimate.
    pub x: DVector<f64>,
    /// Its covariance.
    pub p: DMatrix<f64>,
    /// Joseph-form covariance update (true) or the standard `P - ph ph' / s` (false, the
    /// textbook form the paper uses; the same for the optimal gain, fewer operations).
    pub joseph: bool,
    f_identity: bool,
    ft: DMatrix<f64>,
    tmp: DMatrix<f64>,
    tmpx: DVector<f64>,
    ph: DVector<f64>,
    mh: DVector<f64>,
    k: DVector<f64>,
    yw: DVector<f64>,
}

impl Kf {
    /// A filter at `x0`, `p0`.
    pub fn new(m: Model, x0: DVector<f64>, p0: DMatrix<f64>) -> Result<Kf, String> {
        let n = x0.len();
        let mdim = m.h.nrows();
        let f_identity = m.f == DMatrix::identity(n, n);
        Ok(Kf {
            ft: m.f.transpose(),
            f: m.f,
            q: m.q,
            meas: Meas::new(m.h, m.r)?,
            alt: None,
            x: x0,
            p: p0,
            joseph: true,
            f_identity,
            tmp: DMatrix::zeros(n, n),
            tmpx: DVector::zeros(n),
            ph: DVector::zeros(n),
            mh: DVector::zeros(n),
            k: DVector::zeros(n),
            yw: DVector::zeros(mdim + 1),
        })
    }

    /// Time update.
    pub fn predict(&mut self) {
        if !self.f_identity {
            self.tmpx.gemv(1.0, &self.f, &self.x, 0.0);
            std::mem::swap(&mut self.x, &mut self.tmpx);
            self.tmp.gemm(1.0, &self.f, &self.p, 0.0);
            self.p.gemm(1.0, &self.tmp, &self.ft, 0.0);
            symmetrize(&mut self.p);
        }
        // P + Q stays symmetric when both are.
        self.p += &self.q;
    }

    /// Measurement update with the main model; returns the NIS.
    pub fn update(&mut self, y: &[f64]) -> Result<f64, String> {
        let meas = std::mem::replace(&mut self.meas, Meas::placeholder());
        let r = self.update_impl(&meas, y);
        self.meas = meas;
        r
    }

    /// Measurement update with the alternative model; returns the NIS.
    pub fn update_alt(&mut self, y: &[f64]) -> Result<f64, String> {
        let meas = self.alt.take().ok_or("no alternative measurement model")?;
        let r = self.update_impl(&meas, y);
        self.alt = Some(meas);
        r
    }

    fn update_impl(&mut self, meas: &Meas, y: &[f64]) -> Result<f64, String> {
        let m = meas.hw.nrows();
        if self.yw.len() < m {
            self.yw = DVector::zeros(m);
        }
        // yw = L^-1 y (forward substitution; a division for diagonal R).
        for (i, &yi) in y.iter().enumerate().take(m) {
            let mut v = yi;
            if !meas.diagonal {
                for j in 0..i {
                    v -= meas.l[(i, j)] * self.yw[j];
                }
            }
            self.yw[i] = v / meas.l[(i, i)];
        }
        let mut nis = 0.0;
        for row in 0..m {
            let h = meas.hw.row(row);
            // ph = P h'
            self.ph.gemv(1.0, &self.p, &h.transpose(), 0.0);
            let s = h.dot(&self.ph.transpose()) + 1.0;
            if !(s > 0.0 && s.is_finite()) {
                return Err("innovation variance is not positive (covariance indefinite)".into());
            }
            let innov = self.yw[row] - h.dot(&self.x.transpose());
            nis += innov * innov / s;
            self.k.copy_from(&self.ph);
            self.k /= s;
            self.x.axpy(innov, &self.k, 1.0);
            if self.joseph {
                // Joseph form with A = I - k h: M = A P = P - k ph'; P = M A' + k k'
                //   = M - (M h') k' + k k'.
                self.p.ger(-1.0, &self.k, &self.ph, 1.0);
                self.mh.gemv(1.0, &self.p, &h.transpose(), 0.0);
                self.p.ger(-1.0, &self.mh, &self.k, 1.0);
                self.p.ger(1.0, &self.k, &self.k, 1.0);
            } else {
                self.p.ger(-1.0, &self.k, &self.ph, 1.0);
            }
        }
        symmetrize(&mut self.p);
        Ok(nis)
    }

    /// The gain of the last update with `meas`: `K = P+ H' R^-1 = P+ Hw' L^-1` (allocates).
    pub fn gain(&self) -> DMatrix<f64> {
        let ph = &self.p * self.meas.hw.transpose();
        // Right-multiply by L^-1: solve K L = ph, i.e. L' K' = ph'.
        self.meas
            .l
            .transpose()
            .solve_upper_triangular(&ph.transpose())
            .map_or_else(|| ph.clone(), |kt| kt.transpose())
    }

    /// Inverse of the innovation covariance the next step will see with the main model:
    /// `(H (F P F' + Q) H' + R)^-1` (allocates).
    pub fn next_innovation_cov_inv(&self) -> Option<DMatrix<f64>> {
        let pp = &self.f * &self.p * &self.ft + &self.q;
        let s = &self.meas.h * pp * self.meas.h.transpose() + &self.meas.r;
        s.try_inverse()
    }
}

impl Meas {
    fn placeholder() -> Meas {
        Meas {
            h: DMatrix::zeros(0, 0),
            r: DMatrix::zeros(0, 0),
            l: DMatrix::zeros(0, 0),
            hw: DMatrix::zeros(0, 0),
            diagonal: true,
        }
    }
}

/// Makes `p` exactly symmetric (round-off makes it drift apart, and an asymmetric
/// covariance is how a filter starts to diverge).
fn symmetrize(p: &mut DMatrix<f64>) {
    let n = p.nrows();
    for i in 0..n {
        for j in 0..i {
            let v = 0.5 * (p[(i, j)] + p[(j, i)]);
            p[(i, j)] = v;
            p[(j, i)] = v;
        }
    }
}
