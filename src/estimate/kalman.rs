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
    let nu = y - h * &*x;
    let s = h * &*p * h.transpose() + r;
    // LU, not Cholesky: the paper's sweep includes rho where its Q is indefinite, and the
    // filter is run as written; a singular S is an error.
    let s_inv = s.try_inverse().ok_or("innovation covariance is singular")?;
    let k = &*p * h.transpose() * &s_inv;
    *x += &k * &nu;
    let n = x.len();
    let ikh = DMatrix::identity(n, n) - &k * h;
    *p = &ikh * &*p * ikh.transpose() + &k * r * k.transpose();
    let nis = (nu.transpose() * &s_inv * &nu)[(0, 0)];
    *nu_out = nu;
    *s_inv_out = s_inv;
    Ok((k, nis))
}
