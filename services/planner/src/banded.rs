//! An interior-point QP solver that uses the structure of TrajOpt's subproblems: `minimise
//! 1/2 y'Py + c'y subject to A y <= b` where P couples neighbouring waypoints and every row
//! touches one waypoint or two consecutive ones, plus at most one l1 slack of its own.
//!
//! Mehrotra's predictor-corrector on the normal equations `(P + A'WA) dy = g` (W = Z/S). The
//! variables split in two: *eliminated* ones (the slacks: no off-diagonal P entry, never two in
//! one row), whose block of the normal matrix is diagonal, and the *core* (the waypoints). The
//! slacks are eliminated first (a Schur complement whose fill stays inside each slack's rows),
//! leaving a banded matrix over the core, factored by a banded Cholesky in O(N bw^2): for a
//! 7-DoF arm's 18 free waypoints N = 126 and bw = 13, against O(N^3) dense. The structure is
//! analysed once per subproblem and checked: a QP whose reduced matrix is wider than
//! [`MAX_BANDWIDTH`] is refused ([`BandedFailure::NotBanded`]), and TrajOpt then solves it with
//! Clarabel. Nothing here depends on the band being narrow for correctness, only for speed.
//!
//! No crate does this (a dense or general sparse LDL' ignores the band; LAPACK's `dpbtrf` needs
//! a system LAPACK): see the planner README for the measurements against Clarabel and faer.

use crate::subproblem::{Subproblem, Tolerance};

/// The widest band (in core variables, below the diagonal) taken: 2 x DoF - 1 for a chain of
/// up to 24 joints.
pub const MAX_BANDWIDTH: usize = 47;
/// Interior-point iterations at most (TrajOpt's subproblems take 6-19).
pub const MAX_ITERATIONS: usize = 60;
/// Fraction of the step to the boundary of `s, z >= 0` taken.
const STEP_TO_BOUNDARY: f64 = 0.99;
/// Added to the reduced matrix's diagonal (a direction barely changes; residuals stay exact).
const REGULARISATION: f64 = 1e-11;
/// The starting point's least slack and its complementarity `s z`.
const START_SLACK: f64 = 0.1;
const START_MU: f64 = 1.0;
/// No eliminated variable in a row.
const NONE: usize = usize::MAX;

/// Why the banded solver gave no solution.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BandedFailure {
    #[error(
        "not banded: the reduced normal matrix has bandwidth {bandwidth} (accepted up to {MAX_BANDWIDTH})"
    )]
    NotBanded { bandwidth: usize },
    #[error("the normal matrix is not positive definite (variable {0})")]
    NotPositiveDefinite(usize),
    #[error("no convergence in {MAX_ITERATIONS} iterations (infeasible, unbounded or ill-posed)")]
    NoConvergence,
}

/// A's rows over the solver's variable order (the core, then the eliminated ones): row `r`'s
/// core part is a dense segment `val[ptr[r]..ptr[r + 1]]` over core indices from `first[r]`
/// (gaps filled with zeros), plus `coef[r]` times eliminated variable `elim[r]` (or none).
///
/// Rows of one core entry and no eliminated one (the bounds: half of TrajOpt's rows) are also
/// listed in `unit` (row, core index, value) and the others in `general`, so products take
/// them in a loop of their own.
#[derive(Debug, Clone, Default)]
struct Rows {
    first: Vec<usize>,
    ptr: Vec<usize>,
    val: Vec<f64>,
    elim: Vec<usize>,
    coef: Vec<f64>,
    unit: Vec<(usize, usize, f64)>,
    general: Vec<usize>,
}

impl Rows {
    fn len(&self) -> usize {
        self.first.len()
    }

    #[inline]
    fn segment(&self, r: usize) -> (usize, &[f64]) {
        (self.first[r], &self.val[self.ptr[r]..self.ptr[r + 1]])
    }

    /// Sorts the rows into `unit` and `general`.
    fn classify(&mut self) {
        for r in 0..self.len() {
            let (f, v) = self.segment(r);
            if v.len() == 1 && self.elim[r] == NONE {
                self.unit.push((r, f, v[0]));
            } else {
                self.general.push(r);
            }
        }
    }

    /// `out = A y`, `y` over the solver's order with the eliminated variables from `nc`.
    fn mul(&self, nc: usize, y: &[f64], out: &mut [f64]) {
        for &(r, c, v) in &self.unit {
            out[r] = v * y[c];
        }
        for &r in &self.general {
            let (f, v) = self.segment(r);
            out[r] = dot(v, &y[f..f + v.len()]);
            if self.elim[r] != NONE {
                out[r] += self.coef[r] * y[nc + self.elim[r]];
            }
        }
    }

    /// `out += A'z`.
    fn tmul_add(&self, nc: usize, z: &[f64], out: &mut [f64]) {
        for &(r, c, v) in &self.unit {
            out[c] += v * z[r];
        }
        for &r in &self.general {
            let (f, v) = self.segment(r);
            axpy(z[r], v, &mut out[f..f + v.len()]);
            if self.elim[r] != NONE {
                out[nc + self.elim[r]] += self.coef[r] * z[r];
            }
        }
    }
}

/// An eliminated variable: its original index, P diagonal, the rows it is in, and the core
/// span `lo..lo + width` those rows touch.
#[derive(Debug, Clone, Default)]
struct Eliminated {
    var: usize,
    p_diag: f64,
    rows: Vec<usize>,
    lo: usize,
    width: usize,
}

/// A subproblem's structure, analysed once, in the solver's variable order: the core
/// variables (ascending), then the eliminated ones.
#[derive(Debug, Clone)]
pub struct Banded {
    rows: Rows,
    /// The rank-1 terms of A'WA over the core: a row, and whether the next row has the same
    /// segment negated (an |.| <= pair: one term, weighted by both rows' sum).
    outer: Vec<(usize, bool)>,
    b: Vec<f64>,
    /// c in the solver's order.
    c: Vec<f64>,
    core_vars: Vec<usize>,
    elim: Vec<Eliminated>,
    /// The core part of P in band storage (see [`Band`]); its width is the reduced matrix's.
    p_band: Band,
}

/// A symmetric banded matrix by its lower band, row-major: row `i` holds columns `i - bw ..= i`
/// at offsets `0 ..= bw` (columns below 0 stay zero).
#[derive(Debug, Clone)]
struct Band {
    n: usize,
    bw: usize,
    a: Vec<f64>,
}

impl Band {
    fn zeros(n: usize, bw: usize) -> Self {
        Self {
            n,
            bw,
            a: vec![0.0; n * (bw + 1)],
        }
    }

    /// Where row `i`'s column 0 would be (entry (i, j) is at this + j).
    fn row0(&self, i: usize) -> usize {
        i * (self.bw + 1) + self.bw - i
    }

    /// Adds `f * v v'` for `v` dense from index `first`.
    fn add_outer(&mut self, f: f64, first: usize, v: &[f64]) {
        for (k, &vi) in v.iter().enumerate() {
            let (i, ri) = (first + k, self.row0(first + k));
            axpy(f * vi, &v[..=k], &mut self.a[ri + first..=ri + i]);
        }
    }

    /// `out += A y` (A symmetric, by this lower band).
    fn mul_add(&self, y: &[f64], out: &mut [f64]) {
        for i in 0..self.n {
            let (ri, lo) = (self.row0(i), i.saturating_sub(self.bw));
            let row = &self.a[ri + lo..ri + i];
            out[i] += dot(row, &y[lo..i]) + self.a[ri + i] * y[i];
            axpy(y[i], row, &mut out[lo..i]);
        }
    }

    /// In place: the Cholesky factor L (A = L L'), its diagonal's reciprocals in `inv_diag`,
    /// or the pivot that is not positive. Right-looking: column j, gathered, updates the
    /// trailing rows with contiguous axpys.
    fn factor(&mut self, inv_diag: &mut [f64], col: &mut [f64]) -> Result<(), usize> {
        for (j, inv) in inv_diag.iter_mut().enumerate().take(self.n) {
            let rj = self.row0(j);
            let d = self.a[rj + j];
            if !(d > 0.0 && d.is_finite()) {
                return Err(j);
            }
            let l = d.sqrt();
            self.a[rj + j] = l;
            *inv = 1.0 / l;
            let end = (j + self.bw + 1).min(self.n);
            for (k, i) in (j + 1..end).enumerate() {
                let at = self.row0(i) + j;
                self.a[at] *= *inv;
                col[k] = self.a[at];
            }
            // Rows i > j: L[i][j+1..=i] -= L_ij L[j+1..=i][j].
            for (k, i) in (j + 1..end).enumerate() {
                let ri = self.row0(i);
                axpy(-col[k], &col[..=k], &mut self.a[ri + j + 1..=ri + i]);
            }
        }
        Ok(())
    }

    /// Solves `L L' x = r` in place, with `self` factored (`inv_diag` from [`Band::factor`]).
    fn solve(&self, inv_diag: &[f64], r: &mut [f64]) {
        for i in 0..self.n {
            let (ri, lo) = (self.row0(i), i.saturating_sub(self.bw));
            r[i] = (r[i] - dot(&self.a[ri + lo..ri + i], &r[lo..i])) * inv_diag[i];
        }
        for i in (0..self.n).rev() {
            let (ri, lo) = (self.row0(i), i.saturating_sub(self.bw));
            r[i] *= inv_diag[i];
            let v = r[i];
            axpy(-v, &self.a[ri + lo..ri + i], &mut r[lo..i]);
        }
    }
}

/// The interior-point iterate: primal `y` (solver's order), slacks `s` (`b - Ay` at
/// convergence), duals `z`.
#[derive(Debug, Clone)]
struct Iterate {
    y: Vec<f64>,
    s: Vec<f64>,
    z: Vec<f64>,
}

impl Iterate {
    fn zeros(n: usize, m: usize) -> Self {
        Self {
            y: vec![0.0; n],
            s: vec![0.0; m],
            z: vec![0.0; m],
        }
    }
}

/// One Newton system and its scratch: the reduced band and its factor's diagonal reciprocals,
/// the eliminated variables' diagonals and couplings (over their spans), row weights and
/// vectors.
struct Newton {
    h: Band,
    inv_diag: Vec<f64>,
    column: Vec<f64>,
    d: Vec<f64>,
    coupling: Vec<Vec<f64>>,
    /// Row weights z / s, and 1 / s.
    w: Vec<f64>,
    inv_s: Vec<f64>,
    rows: Vec<f64>,
    vars: Vec<f64>,
}

/// The residuals at an iterate: `r_p = Ay + s - b`, `r_d = Py + c + A'z`, and the
/// complementarity target `r_c` of the direction being computed.
struct Residuals {
    p: Vec<f64>,
    d: Vec<f64>,
    c: Vec<f64>,
}

impl Banded {
    /// Analyses the structure; refuses a QP whose reduced matrix is wider than
    /// [`MAX_BANDWIDTH`].
    pub fn new(sp: &Subproblem) -> Result<Self, BandedFailure> {
        let (n, m) = (sp.n_vars, sp.b.len());
        let pt = &sp.p_upper;
        let a = Csr::of(m, &sp.a.i, &sp.a.j, &sp.a.v);
        let eliminable = eliminable(n, &pt.i, &pt.j, &a);
        let core_vars: Vec<usize> = (0..n).filter(|&j| !eliminable[j]).collect();
        let nc = core_vars.len();
        let mut index = vec![0; n];
        core_vars.iter().enumerate().for_each(|(ci, &j)| index[j] = ci);
        let mut elim: Vec<Eliminated> = Vec::new();
        for j in (0..n).filter(|&j| eliminable[j]) {
            index[j] = elim.len();
            elim.push(Eliminated {
                var: j,
                ..Default::default()
            });
        }
        let rows = segments(&a, &eliminable, &index, &mut elim);
        let mut bw = (0..rows.len())
            .map(|r| rows.segment(r).1.len().saturating_sub(1))
            .max()
            .unwrap_or(0);
        for e in &elim {
            bw = bw.max(e.width.saturating_sub(1));
        }
        for k in 0..pt.len() {
            let (i, j) = (pt.i[k], pt.j[k]);
            if !eliminable[i] && !eliminable[j] {
                bw = bw.max(index[i].abs_diff(index[j]));
            }
        }
        if bw > MAX_BANDWIDTH {
            return Err(BandedFailure::NotBanded { bandwidth: bw });
        }
        let mut p_band = Band::zeros(nc, bw);
        for k in 0..pt.len() {
            let (i, j, v) = (pt.i[k], pt.j[k], pt.v[k]);
            if eliminable[i] {
                elim[index[i]].p_diag += v; // i == j: eliminable variables have no other
            } else {
                let (ci, cj) = (index[i], index[j]);
                let at = p_band.row0(ci.max(cj)) + ci.min(cj);
                p_band.a[at] += v;
            }
        }
        let c = core_vars
            .iter()
            .chain(elim.iter().map(|e| &e.var))
            .map(|&j| sp.c[j])
            .collect();
        Ok(Self {
            outer: outer_terms(&rows),
            rows,
            b: sp.b.clone(),
            c,
            core_vars,
            elim,
            p_band,
        })
    }

    /// Half-bandwidth of the reduced matrix.
    pub fn bandwidth(&self) -> usize {
        self.p_band.bw
    }
    fn nc(&self) -> usize {
        self.core_vars.len()
    }

    /// Solves to `tol` (relative residuals and complementarity; `tol.refinement` is not used):
    /// the solution in the subproblem's variable order.
    pub fn solve(&self, tol: Tolerance) -> Result<Vec<f64>, BandedFailure> {
        let (n, m) = (self.c.len(), self.b.len());
        let mut nt = Newton {
            h: Band::zeros(self.nc(), self.p_band.bw),
            inv_diag: vec![0.0; self.nc()],
            column: vec![0.0; self.p_band.bw + 1],
            d: vec![0.0; self.elim.len()],
            coupling: self.elim.iter().map(|e| vec![0.0; e.width]).collect(),
            w: vec![1.0; m],
            inv_s: vec![1.0; m],
            rows: vec![0.0; m],
            vars: vec![0.0; n],
        };
        let mut it = self.initial(&mut nt)?;
        let mut res = Residuals {
            p: vec![0.0; m],
            d: vec![0.0; n],
            c: vec![0.0; m],
        };
        let (mut aff, mut dir) = (Iterate::zeros(n, m), Iterate::zeros(n, m));
        let (b_norm, c_norm) = (inf_norm(&self.b).max(1.0), inf_norm(&self.c).max(1.0));
        let tol = tol.gap_and_feasibility;
        // The residuals are updated along each step ((1 - alpha) of both: the Newton system's
        // equations, up to rounding) and computed afresh before convergence is declared.
        self.residuals(&it, &mut res);
        let mut exact = true;
        for _ in 0..MAX_ITERATIONS {
            let gap: f64 = dot(&it.s, &it.z);
            let converged = |res: &Residuals, nt: &mut Newton| {
                inf_norm(&res.p) <= tol * b_norm
                    && inf_norm(&res.d) <= tol * c_norm
                    && gap <= tol * self.objective(&it.y, &mut nt.vars).abs().max(1.0)
            };
            if converged(&res, &mut nt) {
                if !exact {
                    self.residuals(&it, &mut res);
                }
                if converged(&res, &mut nt) {
                    return Ok(self.original_order(&it.y));
                }
            }
            for i in 0..m {
                nt.inv_s[i] = 1.0 / it.s[i];
                nt.w[i] = it.z[i] * nt.inv_s[i];
            }
            self.assemble(&mut nt)?;
            // Predictor: r_c = s z.
            for i in 0..m {
                res.c[i] = it.s[i] * it.z[i];
            }
            self.direction(&res, &mut nt, &mut aff);
            let alpha = max_step(&it, &aff).min(1.0);
            let mu = gap / m as f64;
            let mu_aff = (0..m)
                .map(|i| (it.s[i] + alpha * aff.s[i]) * (it.z[i] + alpha * aff.z[i]))
                .sum::<f64>()
                / m as f64;
            let sigma = (mu_aff / mu).powi(3).min(1.0);
            // Corrector: r_c = s z + ds_aff dz_aff - sigma mu.
            for i in 0..m {
                res.c[i] = it.s[i] * it.z[i] + aff.s[i] * aff.z[i] - sigma * mu;
            }
            self.direction(&res, &mut nt, &mut dir);
            let alpha = (STEP_TO_BOUNDARY * max_step(&it, &dir)).min(1.0);
            axpy(alpha, &dir.y, &mut it.y);
            axpy(alpha, &dir.s, &mut it.s);
            axpy(alpha, &dir.z, &mut it.z);
            if !it.y.iter().all(|v| v.is_finite()) {
                break;
            }
            res.p
                .iter_mut()
                .chain(res.d.iter_mut())
                .for_each(|r| *r *= 1.0 - alpha);
            exact = false;
        }
        Err(BandedFailure::NoConvergence)
    }
    fn original_order(&self, y: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; y.len()];
        for (k, &j) in self
            .core_vars
            .iter()
            .chain(self.elim.iter().map(|e| &e.var))
            .enumerate()
        {
            out[j] = y[k];
        }
        out
    }
    fn residuals(&self, it: &Iterate, res: &mut Residuals) {
        self.rows.mul(self.nc(), &it.y, &mut res.p);
        for i in 0..res.p.len() {
            res.p[i] += it.s[i] - self.b[i];
        }
        self.p_mul(&it.y, &mut res.d);
        self.rows.tmul_add(self.nc(), &it.z, &mut res.d);
        axpy(1.0, &self.c, &mut res.d);
    }

    /// The starting point: the least-squares point of the KKT system with W = I,
    /// `(P + A'A) y = -c + A'b`; its slacks `b - Ay` raised to at least [`START_SLACK`] and
    /// duals at `s z = START_MU`. (Mehrotra's shift of every slack by the most negative one
    /// takes 1-2 more iterations here, whose rows mix radians and metres.)
    fn initial(&self, nt: &mut Newton) -> Result<Iterate, BandedFailure> {
        let m = self.b.len();
        nt.w.iter_mut().for_each(|w| *w = 1.0);
        self.assemble(nt)?;
        nt.vars.iter_mut().zip(&self.c).for_each(|(g, c)| *g = -c);
        self.rows.tmul_add(self.nc(), &self.b, &mut nt.vars);
        let mut y = vec![0.0; self.c.len()];
        self.solve_normal(nt, &mut y);
        let mut s = vec![0.0; m];
        self.rows.mul(self.nc(), &y, &mut s);
        s.iter_mut()
            .zip(&self.b)
            .for_each(|(s, b)| *s = (b - *s).max(START_SLACK));
        let z = s.iter().map(|s| START_MU / s).collect();
        Ok(Iterate { y, s, z })
    }

    /// The Newton direction for `res` (its `c` the complementarity target) with `nt` assembled
    /// and factored at `w = z / s`.
    fn direction(&self, res: &Residuals, nt: &mut Newton, out: &mut Iterate) {
        // g = -r_d - A'(W r_p - S^-1 r_c)
        for i in 0..res.p.len() {
            nt.rows[i] = res.c[i] * nt.inv_s[i] - nt.w[i] * res.p[i];
        }
        nt.vars.iter_mut().zip(&res.d).for_each(|(g, r)| *g = -r);
        self.rows.tmul_add(self.nc(), &nt.rows, &mut nt.vars);
        self.solve_normal(nt, &mut out.y);
        self.rows.mul(self.nc(), &out.y, &mut nt.rows);
        for i in 0..res.p.len() {
            let ady = nt.rows[i];
            out.s[i] = -res.p[i] - ady;
            out.z[i] = nt.w[i] * (ady + res.p[i]) - res.c[i] * nt.inv_s[i];
        }
    }

    /// Builds and factors the reduced normal matrix at the row weights `nt.w`: P + A'WA over
    /// the core, the eliminated variables' diagonals and couplings, their Schur complement
    /// subtracted.
    fn assemble(&self, nt: &mut Newton) -> Result<(), BandedFailure> {
        let w = &nt.w;
        nt.h.a.copy_from_slice(&self.p_band.a);
        for &(r, paired) in &self.outer {
            let (f, v) = self.rows.segment(r);
            let wr = if paired { w[r] + w[r + 1] } else { w[r] };
            if let [v0] = v {
                let at = nt.h.row0(f) + f;
                nt.h.a[at] += wr * v0 * v0;
            } else {
                nt.h.add_outer(wr, f, v);
            }
        }
        for (k, e) in self.elim.iter().enumerate() {
            let (d, cp) = (&mut nt.d[k], &mut nt.coupling[k]);
            *d = e.p_diag;
            cp.iter_mut().for_each(|v| *v = 0.0);
            for &r in &e.rows {
                let a_e = self.rows.coef[r];
                *d += w[r] * a_e * a_e;
                let (f, v) = self.rows.segment(r);
                if !v.is_empty() {
                    axpy(w[r] * a_e, v, &mut cp[f - e.lo..f - e.lo + v.len()]);
                }
            }
            if d.is_nan() || *d <= 0.0 {
                return Err(BandedFailure::NotPositiveDefinite(e.var));
            }
            if !cp.is_empty() {
                nt.h.add_outer(-1.0 / *d, e.lo, cp);
            }
        }
        for i in 0..nt.h.n {
            let at = nt.h.row0(i) + i;
            nt.h.a[at] += REGULARISATION;
        }
        nt.h.factor(&mut nt.inv_diag, &mut nt.column)
            .map_err(|i| BandedFailure::NotPositiveDefinite(self.core_vars[i]))
    }

    /// Solves the full normal system for the right-hand side in `nt.vars` with `nt` factored,
    /// into `y`: reduce the eliminated variables, solve the band, recover them.
    fn solve_normal(&self, nt: &mut Newton, y: &mut [f64]) {
        let nc = self.nc();
        y.copy_from_slice(&nt.vars);
        for (k, e) in self.elim.iter().enumerate() {
            let f = y[nc + k] / nt.d[k];
            axpy(-f, &nt.coupling[k], &mut y[e.lo..e.lo + nt.coupling[k].len()]);
        }
        nt.h.solve(&nt.inv_diag, &mut y[..nc]);
        for (k, e) in self.elim.iter().enumerate() {
            let cp = &nt.coupling[k];
            let coupled = dot(cp, &y[e.lo..e.lo + cp.len()]);
            y[nc + k] = (y[nc + k] - coupled) / nt.d[k];
        }
    }

    /// `out = P y` (solver's order).
    fn p_mul(&self, y: &[f64], out: &mut [f64]) {
        let nc = self.nc();
        out[..nc].iter_mut().for_each(|o| *o = 0.0);
        self.p_band.mul_add(&y[..nc], &mut out[..nc]);
        for (k, e) in self.elim.iter().enumerate() {
            out[nc + k] = e.p_diag * y[nc + k];
        }
    }
    fn objective(&self, y: &[f64], scratch: &mut [f64]) -> f64 {
        self.p_mul(y, scratch);
        (0..y.len())
            .map(|i| 0.5 * y[i] * scratch[i] + self.c[i] * y[i])
            .sum()
    }
}

/// Sparse rows by a counting sort of triplets: row `r`'s `(column, value)` entries are
/// `entries[ptr[r]..ptr[r + 1]]`, ascending, duplicates summed.
struct Csr {
    ptr: Vec<usize>,
    entries: Vec<(usize, f64)>,
}

impl Csr {
    fn of(m: usize, i: &[usize], j: &[usize], v: &[f64]) -> Self {
        let mut ptr = vec![0; m + 1];
        i.iter().for_each(|&r| ptr[r + 1] += 1);
        for r in 0..m {
            ptr[r + 1] += ptr[r];
        }
        let mut next = ptr.clone();
        let mut entries = vec![(0, 0.0); i.len()];
        for k in 0..i.len() {
            entries[next[i[k]]] = (j[k], v[k]);
            next[i[k]] += 1;
        }
        // Sort and merge each row, compacting in place.
        let mut kept = 0;
        let mut out_ptr = vec![0; m + 1];
        for r in 0..m {
            let row = &mut entries[ptr[r]..ptr[r + 1]];
            row.sort_unstable_by_key(|e| e.0);
            let start = kept;
            for k in ptr[r]..ptr[r + 1] {
                let e = entries[k];
                if kept > start && entries[kept - 1].0 == e.0 {
                    entries[kept - 1].1 += e.1;
                } else {
                    entries[kept] = e;
                    kept += 1;
                }
            }
            out_ptr[r + 1] = kept;
        }
        entries.truncate(kept);
        Self {
            ptr: out_ptr,
            entries,
        }
    }

    fn rows(&self) -> impl Iterator<Item = &[(usize, f64)]> {
        self.ptr.windows(2).map(|w| &self.entries[w[0]..w[1]])
    }
}

/// Variables that can be eliminated first: no off-diagonal P entry, and never two in one row
/// (of two in a row, the later stays in the core).
fn eliminable(n: usize, pi: &[usize], pj: &[usize], a: &Csr) -> Vec<bool> {
    let mut ok = vec![true; n];
    for (&i, &j) in pi.iter().zip(pj) {
        if i != j {
            ok[i] = false;
            ok[j] = false;
        }
    }
    for row in a.rows() {
        let mut seen = false;
        for &(j, _) in row {
            if ok[j] {
                if seen {
                    ok[j] = false;
                }
                seen = true;
            }
        }
    }
    ok
}

/// A's rows as dense core segments and eliminated entries (see [`Rows`]); each eliminated
/// variable learns its rows and core span.
fn segments(a: &Csr, eliminable: &[bool], index: &[usize], elim: &mut [Eliminated]) -> Rows {
    let mut rows = Rows {
        ptr: vec![0],
        ..Default::default()
    };
    for (r, row) in a.rows().enumerate() {
        let core = || {
            row.iter()
                .filter(|(j, _)| !eliminable[*j])
                .map(|&(j, v)| (index[j], v))
        };
        let first = core().map(|(c, _)| c).min().unwrap_or(0);
        let last = core().map(|(c, _)| c).max();
        let at = rows.val.len();
        if let Some(last) = last {
            rows.val.resize(at + last + 1 - first, 0.0);
            core().for_each(|(c, v)| rows.val[at + c - first] += v);
        }
        rows.first.push(first);
        rows.ptr.push(rows.val.len());
        let e = row.iter().find(|(j, _)| eliminable[*j]);
        rows.elim.push(e.map_or(NONE, |&(j, _)| index[j]));
        rows.coef.push(e.map_or(0.0, |&(_, v)| v));
        if let Some(&(j, _)) = e {
            let el = &mut elim[index[j]];
            el.rows.push(r);
            if let Some(last) = last {
                let hi = if el.width == 0 {
                    last
                } else {
                    (el.lo + el.width - 1).max(last)
                };
                el.lo = if el.width == 0 { first } else { el.lo.min(first) };
                el.width = hi + 1 - el.lo;
            }
        }
    }
    rows.classify();
    rows
}

/// The rank-1 terms of A'WA over the core: each row with a segment, an `|.| <=` pair (the
/// next row's segment the same, negated) as one.
fn outer_terms(rows: &Rows) -> Vec<(usize, bool)> {
    let mut out = Vec::new();
    let mut r = 0;
    while r < rows.len() {
        let (f, v) = rows.segment(r);
        if v.is_empty() {
            r += 1;
            continue;
        }
        let paired = r + 1 < rows.len() && {
            let (f2, v2) = rows.segment(r + 1);
            f == f2 && v.len() == v2.len() && v.iter().zip(v2).all(|(a, b)| *a == -*b)
        };
        out.push((r, paired));
        r += if paired { 2 } else { 1 };
    }
    out
}

/// The largest step keeping `s + a ds` and `z + a dz` nonnegative (infinite if any is).
fn max_step(it: &Iterate, d: &Iterate) -> f64 {
    let ratio = |v: &[f64], dv: &[f64]| {
        v.iter()
            .zip(dv)
            .filter(|(_, d)| **d < 0.0)
            .map(|(v, d)| -v / d)
            .fold(f64::INFINITY, f64::min)
    };
    ratio(&it.s, &d.s).min(ratio(&it.z, &d.z))
}
fn axpy(a: f64, x: &[f64], y: &mut [f64]) {
    y.iter_mut().zip(x).for_each(|(y, x)| *y += a * x);
}

/// With four partial sums (which the compiler can keep in vector lanes).
fn dot(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len().min(y.len());
    let (xc, yc) = (x[..n].chunks_exact(4), y[..n].chunks_exact(4));
    let tail: f64 = xc
        .remainder()
        .iter()
        .zip(yc.remainder())
        .map(|(x, y)| x * y)
        .sum();
    let mut acc = [0.0; 4];
    for (a, b) in xc.zip(yc) {
        for l in 0..4 {
            acc[l] += a[l] * b[l];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}
fn inf_norm(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::settings::QpSolver;
    use crate::subproblem::Triplets;

    /// A QP shaped like TrajOpt's: `blocks` waypoints of `dof` variables, a smoothness cost
    /// coupling neighbours plus a pull to a random point, box rows around 0, rows over two
    /// consecutive waypoints met at 0 (hard), and violated ones with an l1 slack (some as
    /// `|.| <=` pairs).
    fn chain_qp(seed: u64, blocks: usize, dof: usize) -> Subproblem {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let nw = blocks * dof;
        let mut sp = Subproblem {
            n_vars: nw,
            ..Default::default()
        };
        for t in 0..blocks {
            for k in 0..dof {
                let v = t * dof + k;
                sp.p_upper.add_sym(v, v, 2.0 + 0.04);
                if t + 1 < blocks {
                    sp.p_upper.add_sym(v, v + dof, -1.0);
                }
                sp.c.push(rng.random_range(-1.0..1.0));
                let r = rng.random_range(0.1..0.5);
                push_row(&mut sp, &[(v, 1.0)], r);
                push_row(&mut sp, &[(v, -1.0)], r);
            }
        }
        for _ in 0..3 * blocks {
            let t = rng.random_range(0..blocks - 1);
            let coeffs: Vec<(usize, f64)> = (t * dof..(t + 2) * dof)
                .map(|v| (v, rng.random_range(-1.0..1.0)))
                .collect();
            match rng.random_range(0..3) {
                0 => push_row(&mut sp, &coeffs, rng.random_range(0.0..0.05)),
                kind => {
                    let slack = sp.n_vars;
                    sp.n_vars += 1;
                    sp.c.push(10.0);
                    let with_slack = |sign: f64| {
                        let mut c: Vec<(usize, f64)> = coeffs.iter().map(|&(v, a)| (v, sign * a)).collect();
                        c.push((slack, -1.0));
                        c
                    };
                    push_row(&mut sp, &with_slack(1.0), -rng.random_range(0.0..0.05));
                    if kind == 2 {
                        push_row(&mut sp, &with_slack(-1.0), 0.01);
                    }
                    push_row(&mut sp, &[(slack, -1.0)], 0.0);
                }
            }
        }
        sp
    }

    fn push_row(sp: &mut Subproblem, coeffs: &[(usize, f64)], b: f64) {
        let r = sp.b.len();
        coeffs.iter().for_each(|&(j, v)| sp.a.push(r, j, v));
        sp.b.push(b);
    }

    fn reference(sp: &Subproblem) -> f64 {
        let y = sp
            .solve_clarabel(Tolerance::REFERENCE, &mut 0.0)
            .expect("the reference solves it");
        sp.objective(&y)
    }

    #[test]
    fn agrees_with_clarabel_solved_tightly_on_chain_qps() {
        for (seed, blocks, dof) in [(1, 18, 7), (2, 18, 7), (3, 10, 3), (4, 2, 7), (5, 30, 6)] {
            let sp = chain_qp(seed, blocks, dof);
            let qp = Banded::new(&sp).unwrap();
            assert_eq!(qp.bandwidth(), 2 * dof - 1, "seed {seed}");
            let y = qp.solve(Tolerance::BANDED).unwrap();
            let (f, f_ref) = (sp.objective(&y), reference(&sp));
            assert!(
                (f - f_ref).abs() <= 1e-6 * f_ref.abs().max(1.0),
                "seed {seed}: {f} vs {f_ref}"
            );
            assert!(sp.max_violation(&y) <= 1e-6, "seed {seed}");
        }
    }

    #[test]
    fn duplicate_entries_add_up_and_variables_may_come_in_any_order() {
        // The same chain QP with every entry split in two halves and the variables numbered
        // backwards (slacks first): the same optimum.
        let sp = chain_qp(7, 12, 4);
        let rev = |j: usize| sp.n_vars - 1 - j;
        let mut split = Subproblem {
            n_vars: sp.n_vars,
            c: (0..sp.n_vars).map(|j| sp.c[rev(j)]).collect(),
            b: sp.b.clone(),
            ..Default::default()
        };
        for (t, out) in [(&sp.p_upper, &mut split.p_upper), (&sp.a, &mut split.a)] {
            for k in 0..t.len() {
                for _ in 0..2 {
                    out.push(t.i[k], t.j[k], 0.5 * t.v[k]);
                }
            }
        }
        split.p_upper = Triplets {
            i: split.p_upper.j.iter().map(|&j| rev(j)).collect(),
            j: split.p_upper.i.iter().map(|&i| rev(i)).collect(),
            v: split.p_upper.v.clone(),
        };
        split.a.j.iter_mut().for_each(|j| *j = rev(*j));
        let y = split.solve_banded(Tolerance::BANDED, &mut 0.0).unwrap();
        let f_ref = reference(&sp);
        assert!((split.objective(&y) - f_ref).abs() <= 1e-6 * f_ref.abs().max(1.0));
    }

    #[test]
    fn a_qp_that_is_not_banded_is_refused_and_goes_to_clarabel() {
        let mut sp = chain_qp(3, 18, 7);
        // One row coupling the first waypoint with the last.
        push_row(&mut sp, &[(0, 1.0), (17 * 7 + 6, 1.0)], 1.0);
        assert_eq!(
            Banded::new(&sp).unwrap_err(),
            BandedFailure::NotBanded {
                bandwidth: 17 * 7 + 6
            }
        );
        let (mut setup, mut fallbacks) = (0.0, 0);
        let y = sp.solve(QpSolver::Banded, &mut setup, &mut fallbacks).unwrap();
        assert_eq!(fallbacks, 1);
        let f_ref = reference(&sp);
        assert!((sp.objective(&y) - f_ref).abs() <= 1e-5 * f_ref.abs().max(1.0));
        // A banded one is not counted.
        let sp = chain_qp(3, 18, 7);
        sp.solve(QpSolver::Banded, &mut setup, &mut fallbacks).unwrap();
        assert_eq!(fallbacks, 1);
    }

    #[test]
    fn an_infeasible_qp_gives_no_solution() {
        let mut sp = chain_qp(4, 4, 2);
        // y0 >= 1 beside y0 <= r < 0.5.
        push_row(&mut sp, &[(0, -1.0)], -1.0);
        assert_eq!(
            sp.solve_banded(Tolerance::BANDED, &mut 0.0),
            Err(BandedFailure::NoConvergence)
        );
        let mut fallbacks = 0;
        assert!(sp.solve(QpSolver::Banded, &mut 0.0, &mut fallbacks).is_err());
        assert_eq!(fallbacks, 1);
    }

    #[test]
    #[allow(clippy::needless_range_loop)] // a dense matrix filled by (row, column)
    fn the_band_factor_solves_like_a_dense_one() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let (n, bw) = (20, 4);
        let mut band = Band::zeros(n, bw);
        let mut dense = vec![vec![0.0; n]; n];
        for i in 0..n {
            for j in i.saturating_sub(bw)..=i {
                let v = if i == j { 10.0 } else { rng.random_range(-1.0..1.0) };
                let at = band.row0(i) + j;
                band.a[at] = v;
                dense[i][j] = v;
                dense[j][i] = v;
            }
        }
        let x: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut r: Vec<f64> = dense.iter().map(|row| dot(row, &x)).collect();
        let mut ax = vec![0.0; n];
        band.mul_add(&x, &mut ax);
        let (mut inv, mut col) = (vec![0.0; n], vec![0.0; bw + 1]);
        band.factor(&mut inv, &mut col).unwrap();
        band.solve(&inv, &mut r);
        for i in 0..n {
            assert!((r[i] - x[i]).abs() < 1e-12, "{i}");
            assert!((ax[i] - dot(&dense[i], &x)).abs() < 1e-12, "{i}");
        }
        let mut not_pd = Band::zeros(2, 1);
        not_pd.a.copy_from_slice(&[0.0, 1.0, 2.0, 1.0]);
        assert_eq!(not_pd.factor(&mut inv, &mut col), Err(1));
    }
}
