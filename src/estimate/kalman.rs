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
    /// L^-1 H row-major (one contiguous row per whitened measurement).
    hw_rows: Vec<f64>,
    /// R is diagonal (whitening is a division).
    diagonal: bool,
}

impl Meas {
    /// Prepares `h`, `r`; fails when R is not positive definite.
    pub fn new(h: DMatrix<f64>, r: DMatrix<f64>) -> Result<Meas, super::EstimateError> {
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
        let hw_rows = (0..hw.nrows())
            .flat_map(|i| (0..hw.ncols()).map(move |j| (i, j)))
            .map(|(i, j)| hw[(i, j)])
            .collect();
        Ok(Meas {
            h,
            r,
            l,
            hw,
            hw_rows,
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
    /// `ln det` of the whitened innovation covariance of the last update (the sum of the
    /// logs of the sequential innovation variances): with the NIS it gives the update's
    /// log-likelihood up to a term that depends on R alone.
    pub last_log_det: f64,
    f_identity: bool,
    /// Nonzero entries of F: (row, column, value).
    f_nz: Vec<(usize, usize, f64)>,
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
    pub fn new(m: Model, x0: DVector<f64>, p0: DMatrix<f64>) -> Result<Kf, super::EstimateError> {
        let n = x0.len();
        let mdim = m.h.nrows();
        let f_identity = m.f == DMatrix::identity(n, n);
        let f_nz = (0..n)
            .flat_map(|i| (0..n).map(move |l| (i, l)))
            .filter(|&(i, l)| m.f[(i, l)] != 0.0)
            .map(|(i, l)| (i, l, m.f[(i, l)]))
            .collect();
        Ok(Kf {
            f_nz,
            ft: m.f.transpose(),
            f: m.f,
            q: m.q,
            meas: Meas::new(m.h, m.r)?,
            alt: None,
            x: x0,
            p: p0,
            joseph: true,
            last_log_det: 0.0,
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
        let n = self.x.len();
        if !self.f_identity {
            self.tmpx.gemv(1.0, &self.f, &self.x, 0.0);
            std::mem::swap(&mut self.x, &mut self.tmpx);
            // tmp = F P, then P = tmp F', over the nonzero entries of F only (the motion
            // models are mostly identity), on column-major storage.
            let (p, tmp) = (self.p.as_mut_slice(), self.tmp.as_mut_slice());
            tmp.iter_mut().for_each(|v| *v = 0.0);
            for &(i, l, v) in &self.f_nz {
                for j in 0..n {
                    tmp[j * n + i] += v * p[j * n + l];
                }
            }
            p.iter_mut().for_each(|v| *v = 0.0);
            for &(j, l, v) in &self.f_nz {
                let (src, dst) = (l * n, j * n);
                for i in 0..n {
                    p[dst + i] += tmp[src + i] * v;
                }
            }
            symmetrize(&mut self.p);
        }
        // P + Q stays symmetric when both are.
        for (a, b) in self.p.as_mut_slice().iter_mut().zip(self.q.as_slice()) {
            *a += b;
        }
    }

    /// Measurement update with the main model; returns the NIS.
    pub fn update(&mut self, y: &[f64]) -> Result<f64, super::EstimateError> {
        let meas = std::mem::replace(&mut self.meas, Meas::placeholder());
        let r = self.update_impl(&meas, y);
        self.meas = meas;
        r
    }

    /// Measurement update with the alternative model; returns the NIS.
    pub fn update_alt(&mut self, y: &[f64]) -> Result<f64, super::EstimateError> {
        let meas = self.alt.take().ok_or("no alternative measurement model")?;
        let r = self.update_impl(&meas, y);
        self.alt = Some(meas);
        r
    }

    fn update_impl(&mut self, meas: &Meas, y: &[f64]) -> Result<f64, super::EstimateError> {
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
        // Plain loops over the column-major storage: at the sizes here (n of 4 to 35) the
        // generic BLAS-like calls cost more than the arithmetic.
        let n = self.x.len();
        let p = self.p.as_mut_slice();
        let x = self.x.as_mut_slice();
        let ph = self.ph.as_mut_slice();
        let k = self.k.as_mut_slice();
        let mh = self.mh.as_mut_slice();
        let mut nis = 0.0;
        let mut log_det = 0.0;
        for row in 0..m {
            let h = &meas.hw_rows[row * n..(row + 1) * n];
            // ph = P h' (P symmetric: sum of its columns weighted by h).
            mat_vec(p, h, ph, n);
            let s = dot(h, ph) + 1.0;
            if !(s > 0.0 && s.is_finite()) {
                return Err("innovation variance is not positive (covariance indefinite)".into());
            }
            let innov = self.yw[row] - dot(h, x);
            nis += innov * innov / s;
            log_det += s.ln();
            for i in 0..n {
                k[i] = ph[i] / s;
                x[i] += innov * k[i];
            }
            // P -= k ph'
            for (j, col) in p.chunks_exact_mut(n).enumerate() {
                let a = ph[j];
                for i in 0..n {
                    col[i] -= k[i] * a;
                }
            }
            if self.joseph {
                // Joseph form with A = I - k h: after M = A P = P - k ph' (above),
                // P = M A' + k k' = M - (M h') k' + k k'.
                mat_vec(p, h, mh, n);
                for (j, col) in p.chunks_exact_mut(n).enumerate() {
                    let kj = k[j];
                    for i in 0..n {
                        col[i] += (k[i] - mh[i]) * kj;
                    }
                }
            }
        }
        symmetrize(&mut self.p);
        self.last_log_det = log_det;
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
            hw_rows: Vec::new(),
            diagonal: true,
        }
    }
}

/// `out = P v` for column-major `p` (n x n), skipping zero entries of `v`.
#[inline]
fn mat_vec(p: &[f64], v: &[f64], out: &mut [f64], n: usize) {
    out.iter_mut().for_each(|o| *o = 0.0);
    for (j, col) in p.chunks_exact(n).enumerate() {
        let vj = v[j];
        if vj != 0.0 {
            for i in 0..n {
                out[i] += col[i] * vj;
            }
        }
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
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
