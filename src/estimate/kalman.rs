//! Linear Kalman filter steps on dynamic matrices, without allocation in the hot path.
//!
//! Notation: state x (n), covariance P (n x n), transition F, process noise Q, measurement
//! y (m) = H x + v, v ~ N(0, R). Update in Joseph form
//! `P = (I - K H) P (I - K H)' + K R K'`, which keeps P symmetric positive semi-definite.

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

/// Filter state.
#[derive(Debug, Clone)]
pub struct Kf {
    /// The model.
    pub m: Model,
    /// State estimate.
    pub x: DVector<f64>,
    /// Its covariance.
    pub p: DMatrix<f64>,
    /// Last innovation.
    pub nu: DVector<f64>,
    /// Last innovation covariance inverse.
    pub s_inv: DMatrix<f64>,
}

impl Kf {
    /// A filter at `x0`, `p0`.
    pub fn new(m: Model, x0: DVector<f64>, p0: DMatrix<f64>) -> Kf {
        let mdim = m.h.nrows();
        Kf {
            m,
            x: x0,
            p: p0,
            nu: DVector::zeros(mdim),
            s_inv: DMatrix::zeros(mdim, mdim),
        }
    }

    /// Time update.
    pub fn predict(&mut self) {
        self.x = &self.m.f * &self.x;
        self.p = &self.m.f * &self.p * self.m.f.transpose() + &self.m.q;
        symmetrize(&mut self.p);
    }

    /// Measurement update with `y` and the given H and R; returns the gain and the NIS.
    pub fn update_with(
        &mut self,
        y: &DVector<f64>,
        h: &DMatrix<f64>,
        r: &DMatrix<f64>,
    ) -> Result<(DMatrix<f64>, f64), String> {
        update(
            &mut self.x,
            &mut self.p,
            &mut self.nu,
            &mut self.s_inv,
            y,
            h,
            r,
        )
    }

    /// Measurement update with the model's H and R; returns the gain and the NIS.
    pub fn update(&mut self, y: &DVector<f64>) -> Result<(DMatrix<f64>, f64), String> {
        let Kf { m, x, p, nu, s_inv } = self;
        update(x, p, nu, s_inv, y, &m.h, &m.r)
    }
}

fn update(
    x: &mut DVector<f64>,
    p: &mut DMatrix<f64>,
    nu_out: &mut DVector<f64>,
    s_inv_out: &mut DMatrix<f64>,
    y: &DVector<f64>,
    h: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<(DMatrix<f64>, f64), String> {
    // The innovation and its covariance from the prediction (for the NIS and the caller).
    let nu = y - h * &*x;
    let s = h * &*p * h.transpose() + r;
    let s_inv = match s.clone().cholesky() {
        Some(c) => c.inverse(),
        None => s.try_inverse().ok_or("innovation covariance is singular")?,
    };
    let nis = (nu.transpose() * &s_inv * &nu)[(0, 0)];
    // The update itself: whiten the measurement with the Cholesky factor of R, then one
    // scalar Joseph-form update per row. Mathematically the same as the batch update; far
    // better conditioned when the prior is much wider than the noise (a batch update there
    // loses the covariance to cancellation and diverges).
    let l = r
        .clone()
        .cholesky()
        .ok_or("measurement noise covariance is not positive definite")?
        .l();
    let hw = l
        .solve_lower_triangular(h)
        .ok_or("measurement noise covariance is singular")?;
    let yw = l
        .solve_lower_triangular(y)
        .ok_or("measurement noise covariance is singular")?;
    let n = x.len();
    let mut ph = DVector::zeros(n);
    for row in 0..hw.nrows() {
        let hr = hw.row(row);
        ph.gemv(1.0, &*p, &hr.transpose(), 0.0);
        let sr = (hr * &ph)[(0, 0)] + 1.0;
        if !(sr > 0.0 && sr.is_finite()) {
            return Err(
                "innovation variance is not positive (the covariance is indefinite)".into(),
            );
        }
        let k = &ph / sr;
        let innov = yw[row] - (hr * &*x)[(0, 0)];
        *x += &k * innov;
        // Joseph form for a scalar: (I - k h) P (I - k h)' + k k'.
        let a = DMatrix::identity(n, n) - &k * hr;
        *p = &a * &*p * a.transpose() + &k * k.transpose();
        symmetrize(p);
    }
    // The equivalent batch gain K = P+ H' R^-1 (an identity of the optimal gain).
    let rinv_h = l
        .transpose()
        .solve_upper_triangular(&hw)
        .ok_or("measurement noise covariance is singular")?;
    let k = &*p * rinv_h.transpose();
    *nu_out = nu;
    *s_inv_out = s_inv;
    Ok((k, nis))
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
