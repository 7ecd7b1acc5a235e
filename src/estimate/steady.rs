//! Steady state of a time-invariant Kalman filter: detect that the gain has converged, then
//! freeze it.
//!
//! A time-invariant filter's gain converges (discrete Riccati equation) even when some of its
//! state is not observable: the covariance then keeps growing linearly in the unobservable
//! direction, `P(k) = p0 + k dp`, which is what the frozen filter reports as sigma. The
//! unobservable direction must not change the innovation (`H dp H' = 0`), which holds for
//! the models here (the common mode of drift and rate, the integrated angle).
//!
//! Convergence test, every [`Watch::EVERY`] steps: the gain (each row relative to its largest
//! entry) and the covariance increment `dp` (entry (i, j) relative to `sqrt(|dp_ii dp_jj|) +
//! 1e-5 sqrt(P_ii P_jj)`, indices in `skip` left out) change by less than 1e-9 per step,
//! [`Watch::CALM_CHECKS`] checks in a row (512 steps). Measuring `dp` against itself where
//! the covariance grows matters: a slow mode's last decay, small against P, would otherwise
//! add up over a long run (the frozen sigmas then drift from the exact ones by 1e-5).

use super::kalman::Kf;
use nalgebra::DMatrix;

/// Watches a filter for convergence.
#[derive(Debug, Clone, Default)]
pub struct Watch {
    skip: Vec<usize>,
    tick: u32,
    last_gain: Option<DMatrix<f64>>,
    last_p: Option<DMatrix<f64>>,
    last_dp: Option<DMatrix<f64>>,
    calm: u32,
}

impl Watch {
    /// Steps between two checks.
    pub const EVERY: u32 = 64;
    /// Calm checks in a row that freeze the gain.
    pub const CALM_CHECKS: u32 = 8;

    /// A watch that leaves the state indices `skip` out of the covariance test (states whose
    /// variance does not grow linearly, e.g. an angle integrating an unobservable rate).
    pub fn new(skip: &[usize]) -> Watch {
        Watch {
            skip: skip.to_vec(),
            ..Watch::default()
        }
    }

    /// Call after every update of `kf`; returns the frozen filter once converged.
    pub fn observe(&mut self, kf: &Kf) -> Option<Frozen> {
        self.tick += 1;
        if self.tick < Self::EVERY {
            return None;
        }
        self.tick = 0;
        let gain = kf.gain();
        let p = kf.p.clone();
        let per_step = 1.0 / f64::from(Self::EVERY);
        if let (Some(last_k), Some(last_p), Some(last_dp)) =
            (&self.last_gain, &self.last_p, &self.last_dp)
        {
            let mut change: f64 = 0.0;
            for r in 0..gain.nrows() {
                let row_scale = gain.row(r).amax().max(1e-300);
                change = change.max((gain.row(r) - last_k.row(r)).amax() / row_scale);
            }
            let dp = &p - last_p;
            let dim = p.nrows();
            for i in (0..dim).filter(|i| !self.skip.contains(i)) {
                for j in (0..dim).filter(|j| !self.skip.contains(j)) {
                    // Relative to the increment itself where the covariance grows (else
                    // a slow mode's last decay adds up over a long run), to P where not.
                    let grow = (dp[(i, i)].abs() * dp[(j, j)].abs()).sqrt();
                    let scale = (grow + 1e-5 * (p[(i, i)] * p[(j, j)]).sqrt()).max(1e-300);
                    change = change.max((dp[(i, j)] - last_dp[(i, j)]).abs() / scale);
                }
            }
            self.calm = if change * per_step < 1e-9 {
                self.calm + 1
            } else {
                0
            };
        }
        if let Some(last_p) = &self.last_p {
            self.last_dp = Some(&p - last_p);
        }
        if self.calm >= Self::CALM_CHECKS {
            let s_inv = kf.next_innovation_cov_inv()?;
            let dp = self.last_dp.as_ref()? * per_step;
            return Some(Frozen::new(kf, gain, s_inv, p, dp));
        }
        self.last_gain = Some(gain);
        self.last_p = Some(p);
        None
    }
}

/// A filter with its gain frozen: one predict and one gain-times-innovation per step.
#[derive(Debug, Clone)]
pub struct Frozen {
    n: usize,
    m: usize,
    /// Nonzero entries of F (row, column, value); empty when F = I.
    f_nz: Vec<(usize, usize, f64)>,
    /// F has a unit diagonal and is otherwise strictly upper triangular (the motion models):
    /// `f_nz` then holds only the entries above the diagonal, applied in place.
    f_unit_upper: bool,
    /// Nonzero entries of H per row: (row, column, value).
    h_nz: Vec<(usize, usize, f64)>,
    /// Gain, row-major n x m.
    k: Vec<f64>,
    /// Innovation covariance inverse, row-major m x m.
    s_inv: Vec<f64>,
    x: Vec<f64>,
    xp: Vec<f64>,
    nu: Vec<f64>,
    p0: DMatrix<f64>,
    dp: DMatrix<f64>,
    steps: u64,
}

impl Frozen {
    fn new(
        kf: &Kf,
        gain: DMatrix<f64>,
        s_inv: DMatrix<f64>,
        p0: DMatrix<f64>,
        dp: DMatrix<f64>,
    ) -> Frozen {
        let n = kf.x.len();
        let h = &kf.meas.h;
        let m = h.nrows();
        let f = &kf.f;
        let f_unit_upper = (0..n).all(|i| f[(i, i)] == 1.0 && (0..i).all(|j| f[(i, j)] == 0.0));
        // Row by row in ascending order: in place, x_i += F_ij x_j reads x_j (j > i) before
        // row j updates it.
        let f_nz = (0..n)
            .flat_map(|i| (0..n).map(move |j| (i, j)))
            .filter(|&(i, j)| f[(i, j)] != 0.0 && !(f_unit_upper && i == j))
            .map(|(i, j)| (i, j, f[(i, j)]))
            .collect();
        let h_nz = (0..m)
            .flat_map(|i| (0..n).map(move |j| (i, j)))
            .filter(|&(i, j)| h[(i, j)] != 0.0)
            .map(|(i, j)| (i, j, h[(i, j)]))
            .collect();
        Frozen {
            n,
            m,
            f_nz,
            f_unit_upper,
            h_nz,
            k: (0..n)
                .flat_map(|i| (0..m).map(move |j| (i, j)))
                .map(|(i, j)| gain[(i, j)])
                .collect(),
            s_inv: (0..m)
                .flat_map(|i| (0..m).map(move |j| (i, j)))
                .map(|(i, j)| s_inv[(i, j)])
                .collect(),
            x: kf.x.iter().copied().collect(),
            xp: vec![0.0; n],
            nu: vec![0.0; m],
            p0,
            dp,
            steps: 0,
        }
    }

    /// One predict and update with measurement `y`; returns the NIS.
    #[inline]
    pub fn step(&mut self, y: &[f64]) -> f64 {
        let (n, m) = (self.n, self.m);
        if self.f_unit_upper {
            for &(i, j, v) in &self.f_nz {
                self.x[i] += v * self.x[j];
            }
        } else {
            self.xp.iter_mut().for_each(|v| *v = 0.0);
            for &(i, j, v) in &self.f_nz {
                self.xp[i] += v * self.x[j];
            }
            std::mem::swap(&mut self.x, &mut self.xp);
        }
        self.nu[..m].copy_from_slice(&y[..m]);
        for &(i, j, v) in &self.h_nz {
            self.nu[i] -= v * self.x[j];
        }
        for (r, xr) in self.x.iter_mut().enumerate() {
            let row = &self.k[r * m..(r + 1) * m];
            *xr += row.iter().zip(&self.nu).map(|(a, b)| a * b).sum::<f64>();
        }
        let mut nis = 0.0;
        for i in 0..m {
            let row = &self.s_inv[i * m..(i + 1) * m];
            nis += self.nu[i] * row.iter().zip(&self.nu).map(|(a, b)| a * b).sum::<f64>();
        }
        self.steps += 1;
        debug_assert_eq!(self.x.len(), n);
        nis
    }

    /// Current state.
    pub fn x(&self) -> &[f64] {
        &self.x
    }

    /// Current variance of state `i`.
    #[inline]
    pub fn var(&self, i: usize) -> f64 {
        (self.p0[(i, i)] + self.steps as f64 * self.dp[(i, i)]).max(0.0)
    }

    /// Current covariance of states `i` and `j` (unclamped: it may be negative).
    #[inline]
    pub fn cov(&self, i: usize, j: usize) -> f64 {
        self.p0[(i, j)] + self.steps as f64 * self.dp[(i, j)]
    }

    /// Current covariance (`p0 + k dp`).
    pub fn covariance(&self) -> DMatrix<f64> {
        &self.p0 + &self.dp * self.steps as f64
    }
}
