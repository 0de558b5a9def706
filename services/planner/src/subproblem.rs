//! TrajOpt's convex subproblem as data: `minimise 1/2 y'Py + c'y subject to A y <= b`, solved by
//! the banded solver or Clarabel; recorded (`Planner::record_subproblems`) and written in a
//! compact binary form, so QP solvers can be timed and cross-checked on real subproblems
//! (`homearm bench qp`).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

use crate::banded::{Banded, BandedFailure};
use crate::settings::QpSolver;

/// Why a subproblem gave no step.
#[derive(Debug, Clone, PartialEq)]
pub enum QpFailure {
    /// Clarabel refused the QP's data (its message).
    Setup(String),
    /// Clarabel ended without a usable solution: its status (infeasible, an iteration limit,
    /// numerical trouble, ...).
    Status(SolverStatus),
}

/// Sparse entries as triplets (row, column, value); duplicates add up.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Triplets {
    pub i: Vec<usize>,
    pub j: Vec<usize>,
    pub v: Vec<f64>,
}

impl Triplets {
    /// Adds `v` at `(a, b)` of a symmetric matrix kept in its upper triangle (an off-diagonal
    /// entry appears twice in y'Py, the triangle holds it once).
    pub fn add_sym(&mut self, a: usize, b: usize, v: f64) {
        let (i, j) = if a <= b { (a, b) } else { (b, a) };
        self.push(i, j, v);
    }

    pub fn push(&mut self, i: usize, j: usize, v: f64) {
        self.i.push(i);
        self.j.push(j);
        self.v.push(v);
    }

    pub fn len(&self) -> usize {
        self.v.len()
    }

    pub fn is_empty(&self) -> bool {
        self.v.is_empty()
    }
}

/// One subproblem: `P` by its upper triangle, `A y <= b` row-wise.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Subproblem {
    pub n_vars: usize,
    pub p_upper: Triplets,
    pub c: Vec<f64>,
    pub a: Triplets,
    pub b: Vec<f64>,
}

/// How tightly Clarabel solves: TrajOpt's (1e-6, no iterative refinement: the SQP's ratio test
/// judges each step) or a reference's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerance {
    pub gap_and_feasibility: f64,
    pub refinement: bool,
}

impl Tolerance {
    pub const TRAJOPT: Tolerance = Tolerance {
        gap_and_feasibility: 1e-6,
        refinement: false,
    };
    /// The banded solver in TrajOpt: Clarabel's tolerance there. On the 200 recorded Table II
    /// subproblems its objective is within 3.6e-7 of the reference's (1e-7: 4.1e-8, 0.6 more
    /// interior-point iterations per QP, ~9.4 against ~10.0).
    pub const BANDED: Tolerance = Tolerance {
        gap_and_feasibility: 1e-6,
        refinement: false,
    };
    /// For cross-checks: about 1e-9.
    pub const REFERENCE: Tolerance = Tolerance {
        gap_and_feasibility: 1e-9,
        refinement: true,
    };
}

/// Why bytes are not a subproblem.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("not a subproblem: {0}")]
pub struct DecodeError(pub String);

impl Subproblem {
    /// `1/2 y'Py + c'y`.
    pub fn objective(&self, y: &[f64]) -> f64 {
        let p = &self.p_upper;
        let quad: f64 = (0..p.len())
            .map(|k| {
                let (i, j, v) = (p.i[k], p.j[k], p.v[k]);
                if i == j {
                    0.5 * v * y[i] * y[i]
                } else {
                    v * y[i] * y[j]
                }
            })
            .sum();
        quad + self.c.iter().zip(y).map(|(c, y)| c * y).sum::<f64>()
    }

    /// The largest violation of `A y <= b` (0 when all hold).
    pub fn max_violation(&self, y: &[f64]) -> f64 {
        let mut ay = vec![0.0; self.b.len()];
        for k in 0..self.a.len() {
            ay[self.a.i[k]] += self.a.v[k] * y[self.a.j[k]];
        }
        ay.iter()
            .zip(&self.b)
            .map(|(l, r)| (l - r).max(0.0))
            .fold(0.0, f64::max)
    }

    /// Solves with Clarabel (`A y <= b` as a nonnegative cone) at `tol`, adding the solver's
    /// setup time to `setup_ms`.
    pub fn solve_clarabel(&self, tol: Tolerance, setup_ms: &mut f64) -> Result<Vec<f64>, QpFailure> {
        let nv = self.n_vars;
        let p = &self.p_upper;
        let pm = CscMatrix::new_from_triplets(nv, nv, p.i.clone(), p.j.clone(), p.v.clone());
        let m = self.b.len();
        let am = CscMatrix::new_from_triplets(m, nv, self.a.i.clone(), self.a.j.clone(), self.a.v.clone());
        let cones = [SupportedConeT::NonnegativeConeT(m)];
        let t = tol.gap_and_feasibility;
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(100)
            .tol_gap_abs(t)
            .tol_gap_rel(t)
            .tol_feas(t)
            .iterative_refinement_enable(tol.refinement)
            .build()
            .expect("valid Clarabel settings");
        let mut solver = crate::profile::timed(setup_ms, || {
            DefaultSolver::new(&pm, &self.c, &am, &self.b, &cones, settings)
        })
        .map_err(|e| QpFailure::Setup(format!("{e:?}")))?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(solver.solution.x),
            other => Err(QpFailure::Status(other)),
        }
    }

    /// Solves as TrajOpt does with `solver`: a subproblem the banded solver refuses (not
    /// banded) or does not solve goes to Clarabel, counted in `fallbacks`; each solver's setup
    /// is added to `setup_ms`.
    pub fn solve(
        &self,
        solver: QpSolver,
        setup_ms: &mut f64,
        fallbacks: &mut usize,
    ) -> Result<Vec<f64>, QpFailure> {
        if solver == QpSolver::Banded {
            match self.solve_banded(Tolerance::BANDED, setup_ms) {
                Ok(y) => return Ok(y),
                Err(_) => *fallbacks += 1,
            }
        }
        self.solve_clarabel(Tolerance::TRAJOPT, setup_ms)
    }

    /// Solves with the banded interior-point solver ([`crate::banded`]) at `tol`, adding its
    /// structure analysis to `setup_ms`.
    pub fn solve_banded(&self, tol: Tolerance, setup_ms: &mut f64) -> Result<Vec<f64>, BandedFailure> {
        let qp = crate::profile::timed(setup_ms, || Banded::new(self))?;
        qp.solve(tol)
    }

    /// Little-endian bytes: counts (u32 n_vars, rows, P and A entries), then P's entries (u16
    /// row, u16 column, f64), c, A's entries, b.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(
            16 + 12 * (self.p_upper.len() + self.a.len()) + 8 * (self.c.len() + self.b.len()),
        );
        for n in [self.n_vars, self.b.len(), self.p_upper.len(), self.a.len()] {
            out.extend((n as u32).to_le_bytes());
        }
        let entries = |t: &Triplets, out: &mut Vec<u8>| {
            for k in 0..t.len() {
                out.extend((t.i[k] as u16).to_le_bytes());
                out.extend((t.j[k] as u16).to_le_bytes());
                out.extend(t.v[k].to_le_bytes());
            }
        };
        entries(&self.p_upper, &mut out);
        self.c.iter().for_each(|v| out.extend(v.to_le_bytes()));
        entries(&self.a, &mut out);
        self.b.iter().for_each(|v| out.extend(v.to_le_bytes()));
        out
    }

    /// The inverse of [`Subproblem::to_bytes`], checked: lengths, indices in range, finite
    /// values, P upper-triangular.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, DecodeError> {
        let mut r = Reader { bytes, at: 0 };
        let [n_vars, rows, n_p, n_a] = [r.u32()?, r.u32()?, r.u32()?, r.u32()?].map(|n| n as usize);
        if n_vars == 0 || n_vars > u16::MAX as usize || rows > u16::MAX as usize {
            return Err(DecodeError(format!(
                "{n_vars} variables, {rows} rows: accepted 1..65535 each"
            )));
        }
        let p_upper = r.entries(n_p, n_vars, n_vars)?;
        if (0..p_upper.len()).any(|k| p_upper.i[k] > p_upper.j[k]) {
            return Err(DecodeError("P has an entry below its diagonal".into()));
        }
        let c = r.values(n_vars)?;
        let a = r.entries(n_a, rows, n_vars)?;
        let b = r.values(rows)?;
        if r.at != bytes.len() {
            return Err(DecodeError(format!("{} bytes left over", bytes.len() - r.at)));
        }
        Ok(Self {
            n_vars,
            p_upper,
            c,
            a,
            b,
        })
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], DecodeError> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.bytes.len());
        let end = end.ok_or_else(|| DecodeError(format!("truncated at byte {}", self.at)))?;
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u32(&mut self) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().expect("4 bytes")))
    }
    fn u16(&mut self) -> Result<usize, DecodeError> {
        Ok(u16::from_le_bytes(self.take(2)?.try_into().expect("2 bytes")) as usize)
    }
    fn f64(&mut self) -> Result<f64, DecodeError> {
        let v = f64::from_le_bytes(self.take(8)?.try_into().expect("8 bytes"));
        v.is_finite()
            .then_some(v)
            .ok_or_else(|| DecodeError(format!("a value is {v} at byte {}", self.at - 8)))
    }
    fn values(&mut self, n: usize) -> Result<Vec<f64>, DecodeError> {
        (0..n).map(|_| self.f64()).collect()
    }
    fn entries(&mut self, n: usize, rows: usize, cols: usize) -> Result<Triplets, DecodeError> {
        let mut t = Triplets::default();
        for _ in 0..n {
            let (i, j, v) = (self.u16()?, self.u16()?, self.f64()?);
            if i >= rows || j >= cols {
                return Err(DecodeError(format!("entry ({i}, {j}) outside {rows} x {cols}")));
            }
            t.push(i, j, v);
        }
        Ok(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// min 1/2 (y0^2 + y1^2) - y0 - y1 s.t. y0 + y1 <= 1: y = (0.5, 0.5), objective -0.75.
    fn small() -> Subproblem {
        let mut p = Triplets::default();
        p.add_sym(0, 0, 1.0);
        p.add_sym(1, 1, 1.0);
        let mut a = Triplets::default();
        a.push(0, 0, 1.0);
        a.push(0, 1, 1.0);
        Subproblem {
            n_vars: 2,
            p_upper: p,
            c: vec![-1.0, -1.0],
            a,
            b: vec![1.0],
        }
    }

    #[test]
    fn a_small_qp_solves_and_round_trips_its_bytes() {
        let q = small();
        let y = q.solve_clarabel(Tolerance::REFERENCE, &mut 0.0).unwrap();
        assert!((y[0] - 0.5).abs() < 1e-7 && (y[1] - 0.5).abs() < 1e-7, "{y:?}");
        assert!((q.objective(&y) + 0.75).abs() < 1e-9);
        assert!(q.max_violation(&y) < 1e-9 && q.max_violation(&[1.0, 1.0]) == 1.0);
        let bytes = q.to_bytes();
        assert_eq!(Subproblem::from_bytes(&bytes).unwrap(), q);
        assert!(
            Subproblem::from_bytes(&bytes[..bytes.len() - 1]).is_err(),
            "truncated"
        );
        let mut more = bytes.clone();
        more.push(0);
        assert!(Subproblem::from_bytes(&more).is_err(), "left over");
        let mut bad = bytes.clone();
        bad[16] = 9; // P's first entry's row index: outside 2 x 2
        assert!(Subproblem::from_bytes(&bad).unwrap_err().0.contains("outside"));
    }
}
