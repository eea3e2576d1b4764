//! Riccati-recursion interior point: the same primal-dual method as [`super::fast`], but
//! each Newton step is solved stage by stage (an LQR backward/forward pass) instead of
//! forming and factoring the condensed normal matrix. Nothing is condensed, so the QP
//! build costs only the linearization. The states are kept consistent with the inputs
//! (the dynamics are linear, so Newton steps preserve them exactly).
//!
//! As in the dense backend the problem is first split into the groups of actuators the
//! linearized model couples; each group carries only the states that influence it
//! (2 states for a lone clutch or select actuator, 4 for the shift actuator while the
//! synchronizer acts). Per iteration and stage that is a few dozen flops instead of the
//! O(N) row updates of the condensed normal matrix.
//!
//! Per iteration the Riccati matrices are factored once and shared by the predictor and
//! the corrector, which only run the linear recursions.
//!
//! Scope: no input-rate weight and no move blocking (those couple stages); the fast
//! backend uses its dense path for them.

use super::clock::Deadline;
use super::model::{NU, NX, idx};
use super::solver::{QpProblem, QpReport, QpStatus};

const MAX_NX: usize = NX;
const MAX_NU: usize = NU;

/// One coupled group: the actuators (inputs) and the states that influence them.
#[derive(Clone, Copy, Debug, Default)]
struct Group {
    inputs: [usize; MAX_NU],
    nu: usize,
    states: [usize; MAX_NX],
    nx: usize,
}

/// Splits the step's discrete model into independent groups.
fn groups(
    ad: &nalgebra::SMatrix<f64, NX, NX>,
    bd: &nalgebra::SMatrix<f64, NX, NU>,
) -> ([Group; NU], usize) {
    // closure[a][i]: state i influences actuator a's speed or position.
    let mut closure = [[false; NX]; NU];
    for a in 0..NU {
        let c = &mut closure[a];
        c[idx::SPEED[a]] = true;
        c[idx::POSITION[a]] = true;
        for _ in 0..NX {
            for i in 0..NX {
                if c[i] {
                    for k in 0..NX {
                        if ad[(i, k)] != 0.0 {
                            c[k] = true;
                        }
                    }
                }
            }
        }
    }
    let mut label = [0usize, 1, 2];
    for _ in 0..2 {
        for a in 0..NU {
            for b in 0..NU {
                let feeds = (0..NX).any(|i| closure[a][i] && bd[(i, b)] != 0.0);
                if feeds {
                    let l = label[a].min(label[b]);
                    label[a] = l;
                    label[b] = l;
                }
            }
        }
    }
    let mut out = [Group::default(); NU];
    let mut count = 0;
    for l in 0..NU {
        let mut g = Group::default();
        let mut in_group = [false; NX];
        for a in 0..NU {
            if label[a] == l {
                g.inputs[g.nu] = a;
                g.nu += 1;
                for i in 0..NX {
                    in_group[i] |= closure[a][i];
                }
            }
        }
        if g.nu == 0 {
            continue;
        }
        for i in 0..NX {
            if in_group[i] {
                g.states[g.nx] = i;
                g.nx += 1;
            }
        }
        out[count] = g;
        count += 1;
    }
    (out, count)
}

type Mat = [[f64; MAX_NX]; MAX_NX];
type MatU = [[f64; MAX_NU]; MAX_NX];

/// Buffers for one horizon, sized at start-up.
#[derive(Debug)]
pub struct RiccatiIpm {
    steps: usize,
    z: Vec<f64>,
    // Group-local data.
    a: Mat,
    b: MatU,
    e: [f64; MAX_NX],
    x0: [f64; MAX_NX],
    nx: usize,
    nu: usize,
    speed_loc: [usize; MAX_NU],
    pos_loc: [usize; MAX_NU],
    q_pos: [f64; MAX_NU],
    r_pos: [f64; MAX_NU],
    ref_pos: [f64; MAX_NU],
    r_in: [f64; MAX_NU],
    u_target: [f64; MAX_NU],
    wmax: [f64; MAX_NU],
    speed_bound: [f64; MAX_NU],
    ct_v: [f64; MAX_NU],
    ct_w: [f64; MAX_NU],
    // Trajectory and step (stage-major).
    x: Vec<[f64; MAX_NX]>,
    u: Vec<[f64; MAX_NU]>,
    dx: Vec<[f64; MAX_NX]>,
    du: Vec<[f64; MAX_NU]>,
    // Riccati factors, flat per stage with the group's dimensions as strides.
    pf: Vec<f64>,
    pvf: Vec<f64>,
    gainf: Vec<f64>,
    // Cholesky factors of the stage input Hessians and their cross terms with the state.
    lf: Vec<f64>,
    sxf: Vec<f64>,
    ff: Vec<[f64; MAX_NU]>,
    // Constraints: kind (0 box, 1 torque, 2 speed) x stage x input.
    c: Vec<f64>,
    dc: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    sl: Vec<f64>,
    su: Vec<f64>,
    ll: Vec<f64>,
    lu: Vec<f64>,
    dsl: Vec<f64>,
    dsu: Vec<f64>,
    dll: Vec<f64>,
    dlu: Vec<f64>,
    rl: Vec<f64>,
    ru: Vec<f64>,
    rcl: Vec<f64>,
    rcu: Vec<f64>,
    gam: Vec<f64>,
    w: Vec<f64>,
    isl: Vec<f64>,
    isu: Vec<f64>,
    grad_u: Vec<[f64; MAX_NU]>,
}

impl RiccatiIpm {
    /// Buffers for horizon `steps` (start-up only).
    pub fn new(steps: usize) -> Self {
        let nc = 3 * steps * MAX_NU;
        let v = || vec![0.0; nc];
        Self {
            steps,
            z: vec![0.0; NU * steps],
            a: [[0.0; MAX_NX]; MAX_NX],
            b: [[0.0; MAX_NU]; MAX_NX],
            e: [0.0; MAX_NX],
            x0: [0.0; MAX_NX],
            nx: 0,
            nu: 0,
            speed_loc: [0; MAX_NU],
            pos_loc: [0; MAX_NU],
            q_pos: [0.0; MAX_NU],
            r_pos: [0.0; MAX_NU],
            ref_pos: [0.0; MAX_NU],
            r_in: [0.0; MAX_NU],
            u_target: [0.0; MAX_NU],
            wmax: [0.0; MAX_NU],
            speed_bound: [0.0; MAX_NU],
            ct_v: [0.0; MAX_NU],
            ct_w: [0.0; MAX_NU],
            x: vec![[0.0; MAX_NX]; steps + 1],
            u: vec![[0.0; MAX_NU]; steps],
            dx: vec![[0.0; MAX_NX]; steps + 1],
            du: vec![[0.0; MAX_NU]; steps],
            pf: vec![0.0; (steps + 1) * MAX_NX * MAX_NX],
            pvf: vec![0.0; (steps + 1) * MAX_NX],
            gainf: vec![0.0; steps * MAX_NU * MAX_NX],
            lf: vec![0.0; steps * MAX_NU * MAX_NU],
            sxf: vec![0.0; steps * MAX_NU * MAX_NX],
            ff: vec![[0.0; MAX_NU]; steps],
            c: v(),
            dc: v(),
            lo: v(),
            hi: v(),
            sl: v(),
            su: v(),
            ll: v(),
            lu: v(),
            dsl: v(),
            dsu: v(),
            dll: v(),
            dlu: v(),
            rl: v(),
            ru: v(),
            rcl: v(),
            rcu: v(),
            gam: v(),
            w: v(),
            isl: v(),
            isu: v(),
            grad_u: vec![[0.0; MAX_NU]; steps],
        }
    }

    /// Scaled solution `z[actuator * N + step]` of the last solve.
    pub fn solution(&self) -> &[f64] {
        &self.z
    }

    fn ci(&self, kind: usize, j: usize, a: usize) -> usize {
        (kind * self.steps + j) * self.nu + a
    }

    fn load(&mut self, g: &Group, problem: &QpProblem<'_>) {
        let s = problem.step;
        let c = problem.constants;
        let vs = c.supply_v;
        self.nx = g.nx;
        self.nu = g.nu;
        for (li, &gi) in g.states[..g.nx].iter().enumerate() {
            for (lk, &gk) in g.states[..g.nx].iter().enumerate() {
                self.a[li][lk] = s.model.ad[(gi, gk)];
            }
            for (la, &ga) in g.inputs[..g.nu].iter().enumerate() {
                self.b[li][la] = vs * s.model.bd[(gi, ga)];
            }
            self.e[li] = s.model.ed[gi];
            self.x0[li] = s.x0[gi];
        }
        for (la, &ga) in g.inputs[..g.nu].iter().enumerate() {
            let loc = |state: usize| {
                g.states[..g.nx]
                    .iter()
                    .position(|&v| v == state)
                    .unwrap_or(0)
            };
            self.speed_loc[la] = loc(idx::SPEED[ga]);
            self.pos_loc[la] = loc(idx::POSITION[ga]);
            self.q_pos[la] = 2.0 * c.output_weight_per_m2[ga];
            self.ref_pos[la] = s.reference_m[ga];
            self.r_in[la] = 2.0 * c.input_weight_per_v2[ga] * vs * vs;
            self.u_target[la] = s.u_hold[ga] / vs;
            self.wmax[la] = c.speed_limit_rad_s[ga];
            self.speed_bound[la] = (s.x0[idx::SPEED[ga]].abs() / c.speed_limit_rad_s[ga]).max(1.0);
            let ct = c.torque_constant[ga] / (c.resistance_ohm[ga] * c.torque_limit_n_m[ga]);
            self.ct_v[la] = ct * vs;
            self.ct_w[la] = ct * c.torque_constant[ga];
            self.r_pos[la] = 0.0;
        }
    }

    /// States from inputs (the dynamics hold exactly for the iterate).
    fn simulate(&mut self) {
        match (self.nx, self.nu) {
            (2, 1) => self.simulate_dims::<2, 1>(),
            (4, 1) => self.simulate_dims::<4, 1>(),
            (6, 2) => self.simulate_dims::<6, 2>(),
            _ => self.simulate_dims::<0, 0>(),
        }
    }

    fn simulate_dims<const NXG: usize, const NUG: usize>(&mut self) {
        let nx = if NXG == 0 { self.nx } else { NXG };
        let nu = if NUG == 0 { self.nu } else { NUG };
        self.x[0][..nx].copy_from_slice(&self.x0[..nx]);
        for j in 0..self.steps {
            let mut next = [0.0; MAX_NX];
            for i in 0..nx {
                let mut v = self.e[i];
                for k in 0..nx {
                    v += self.a[i][k] * self.x[j][k];
                }
                for a in 0..nu {
                    v += self.b[i][a] * self.u[j][a];
                }
                next[i] = v;
            }
            self.x[j + 1] = next;
        }
    }

    /// Constraint values of a trajectory `(xs, us)` into `out` (as deltas when `delta`).
    fn constraints(
        &self,
        xs: &[[f64; MAX_NX]],
        us: &[[f64; MAX_NU]],
        delta: bool,
        out: &mut [f64],
    ) {
        for j in 0..self.steps {
            for a in 0..self.nu {
                out[self.ci(0, j, a)] = us[j][a];
                let w = if j == 0 {
                    if delta {
                        0.0
                    } else {
                        self.x0[self.speed_loc[a]]
                    }
                } else {
                    xs[j][self.speed_loc[a]]
                };
                out[self.ci(1, j, a)] = self.ct_v[a] * us[j][a] - self.ct_w[a] * w;
                out[self.ci(2, j, a)] = xs[j + 1][self.speed_loc[a]] / self.wmax[a];
            }
        }
    }

    /// Factors the Newton system of the current iterate: barrier weights, the Riccati
    /// matrices `P_j`, the gains `K_j` and the Cholesky factors of the stage input Hessians.
    /// The predictor and the corrector share the matrix, so this runs once per iteration
    /// and [`Self::direction`] only does the linear (vector) recursions.
    /// Dispatches to a copy compiled for the group's dimensions: with 2 states and one
    /// input the loops are tiny, and fixed bounds let the compiler unroll them.
    fn factor(&mut self) {
        match (self.nx, self.nu) {
            (2, 1) => self.factor_dims::<2, 1>(),
            (4, 1) => self.factor_dims::<4, 1>(),
            (6, 2) => self.factor_dims::<6, 2>(),
            _ => self.factor_dims::<0, 0>(),
        }
    }

    /// [`Self::factor`] for `NXG` states and `NUG` inputs (0 = read from `self`).
    fn factor_dims<const NXG: usize, const NUG: usize>(&mut self) {
        let nx = if NXG == 0 { self.nx } else { NXG };
        let nu = if NUG == 0 { self.nu } else { NUG };
        let n = self.steps;
        let m = 3 * n * nu;
        // Inverse slacks (reused by both directions) and the barrier weights.
        {
            let (sl, su, ll, lu) = (&self.sl[..m], &self.su[..m], &self.ll[..m], &self.lu[..m]);
            let (isl_out, isu_out, w_out) =
                (&mut self.isl[..m], &mut self.isu[..m], &mut self.w[..m]);
            for c in 0..m {
                let (isl, isu) = (1.0 / sl[c], 1.0 / su[c]);
                isl_out[c] = isl;
                isu_out[c] = isu;
                w_out[c] = ll[c] * isl + lu[c] * isu;
            }
        }
        let (af, bf) = self.flat_model::<NXG, NUG>();
        let pstride = MAX_NX * MAX_NX;
        // Terminal stage N: tracking plus the speed rows at stage N.
        self.pf[n * pstride..n * pstride + nx * nx]
            .iter_mut()
            .for_each(|v| *v = 0.0);
        self.stage_state_quadratic(n);
        for j in (0..n).rev() {
            let next = (j + 1) * pstride;
            let mut pb = [0.0; MAX_NX * MAX_NU];
            let mut pa = [0.0; MAX_NX * MAX_NX];
            {
                let pn = &self.pf[next..next + nx * nx];
                for i in 0..nx {
                    let prow = &pn[i * nx..(i + 1) * nx];
                    for a in 0..nu {
                        let mut v = 0.0;
                        for k in 0..nx {
                            v += prow[k] * bf[k * nu + a];
                        }
                        pb[i * nu + a] = v;
                    }
                    for c in 0..nx {
                        let mut v = 0.0;
                        for k in 0..nx {
                            v += prow[k] * af[k * nx + c];
                        }
                        pa[i * nx + c] = v;
                    }
                }
            }
            // Stage input terms: R + box/torque barrier, cross term with the speed state.
            let mut ru = [0.0; MAX_NU * MAX_NU];
            let mut sx = [0.0; MAX_NU * MAX_NX];
            for a in 0..nu {
                for b2 in 0..nu {
                    let mut v = 0.0;
                    for k in 0..nx {
                        v += bf[k * nu + a] * pb[k * nu + b2];
                    }
                    ru[a * nu + b2] += v;
                }
                for c in 0..nx {
                    let mut v = 0.0;
                    for k in 0..nx {
                        v += bf[k * nu + a] * pa[k * nx + c];
                    }
                    sx[a * nx + c] = v;
                }
            }
            // Barrier terms after the products (the products stay in registers).
            for a in 0..nu {
                let (cb, ct) = (self.ci(0, j, a), self.ci(1, j, a));
                ru[a * nu + a] +=
                    self.r_in[a] + self.w[cb] + self.w[ct] * self.ct_v[a] * self.ct_v[a];
                if j >= 1 {
                    sx[a * nx + self.speed_loc[a]] -= self.w[ct] * self.ct_v[a] * self.ct_w[a];
                }
            }
            // Cholesky of ru (nu <= 3); K = -ru^-1 sx.
            let loff = j * MAX_NU * MAX_NU;
            let mut l = [0.0; MAX_NU * MAX_NU];
            for c in 0..nu {
                let mut d = ru[c * nu + c];
                for p in 0..c {
                    d -= l[c * nu + p] * l[c * nu + p];
                }
                let d = d.max(1e-300).sqrt();
                l[c * nu + c] = d;
                for r in (c + 1)..nu {
                    let mut v = ru[r * nu + c];
                    for p in 0..c {
                        v -= l[r * nu + p] * l[c * nu + p];
                    }
                    l[r * nu + c] = v / d;
                }
            }
            // Reciprocal diagonal: the solves multiply instead of divide (the backward
            // pass is a serial chain, so division latency would add up over the stages).
            for c in 0..nu {
                l[c * nu + c] = 1.0 / l[c * nu + c];
            }
            self.lf[loff..loff + nu * nu].copy_from_slice(&l[..nu * nu]);
            let goff = j * MAX_NU * MAX_NX;
            self.sxf[goff..goff + nu * nx].copy_from_slice(&sx[..nu * nx]);
            for c in 0..nx {
                let mut col = [0.0; MAX_NU];
                for a in 0..nu {
                    col[a] = sx[a * nx + c];
                }
                chol_solve(&l, nu, &mut col);
                for a in 0..nu {
                    self.gainf[goff + a * nx + c] = -col[a];
                }
            }
            if j == 0 {
                break;
            }
            // P = Q + A'PA + sx' K  (sx' K = -sx' ru^-1 sx).
            // P is symmetric: the upper triangle is computed and mirrored.
            let cur = j * pstride;
            let mut gain = [0.0; MAX_NU * MAX_NX];
            gain[..nu * nx].copy_from_slice(&self.gainf[goff..goff + nu * nx]);
            let pj = &mut self.pf[cur..cur + nx * nx];
            for r in 0..nx {
                for c in r..nx {
                    let mut v = 0.0;
                    for k in 0..nx {
                        v += af[k * nx + r] * pa[k * nx + c];
                    }
                    for a in 0..nu {
                        v += sx[a * nx + r] * gain[a * nx + c];
                    }
                    pj[r * nx + c] = v;
                    pj[c * nx + r] = v;
                }
            }
            self.stage_state_quadratic(j);
        }
    }

    /// Row-major copies of the group's `A` and `B` with the group's dimensions as strides.
    fn flat_model<const NXG: usize, const NUG: usize>(
        &self,
    ) -> ([f64; MAX_NX * MAX_NX], [f64; MAX_NX * MAX_NU]) {
        let nx = if NXG == 0 { self.nx } else { NXG };
        let nu = if NUG == 0 { self.nu } else { NUG };
        let mut af = [0.0; MAX_NX * MAX_NX];
        let mut bf = [0.0; MAX_NX * MAX_NU];
        for i in 0..nx {
            for k in 0..nx {
                af[i * nx + k] = self.a[i][k];
            }
            for a in 0..nu {
                bf[i * nu + a] = self.b[i][a];
            }
        }
        (af, bf)
    }

    /// Newton step for the complementarity residuals in `rcl`/`rcu` with the factors of
    /// [`Self::factor`]: the LQR's linear backward pass and the forward pass.
    fn direction(&mut self) {
        match (self.nx, self.nu) {
            (2, 1) => self.direction_dims::<2, 1>(),
            (4, 1) => self.direction_dims::<4, 1>(),
            (6, 2) => self.direction_dims::<6, 2>(),
            _ => self.direction_dims::<0, 0>(),
        }
    }

    /// [`Self::direction`] for `NXG` states and `NUG` inputs (0 = read from `self`).
    fn direction_dims<const NXG: usize, const NUG: usize>(&mut self) {
        let nx = if NXG == 0 { self.nx } else { NXG };
        let nu = if NUG == 0 { self.nu } else { NUG };
        let n = self.steps;
        let m = 3 * n * nu;
        // gam = v - (ll - lu) with v from the complementarity and slack residuals.
        {
            let (rcl, ll, rl, isl) = (&self.rcl[..m], &self.ll[..m], &self.rl[..m], &self.isl[..m]);
            let (rcu, lu, ru, isu) = (&self.rcu[..m], &self.lu[..m], &self.ru[..m], &self.isu[..m]);
            let gam = &mut self.gam[..m];
            for c in 0..m {
                let v = (rcl[c] + ll[c] * rl[c]) * isl[c] - (rcu[c] + lu[c] * ru[c]) * isu[c];
                gam[c] = v - (ll[c] - lu[c]);
            }
        }
        let (af, bf) = self.flat_model::<NXG, NUG>();
        self.pvf[n * MAX_NX..n * MAX_NX + nx]
            .iter_mut()
            .for_each(|v| *v = 0.0);
        self.stage_state_linear(n);
        for j in (0..n).rev() {
            let mut pvn = [0.0; MAX_NX];
            pvn[..nx].copy_from_slice(&self.pvf[(j + 1) * MAX_NX..(j + 1) * MAX_NX + nx]);
            let mut rv = [0.0; MAX_NU];
            for a in 0..nu {
                let (cb, ct) = (self.ci(0, j, a), self.ci(1, j, a));
                rv[a] += self.grad_u[j][a] + self.gam[cb] + self.gam[ct] * self.ct_v[a];
                let mut v = 0.0;
                for k in 0..nx {
                    v += bf[k * nu + a] * pvn[k];
                }
                rv[a] += v;
            }
            let loff = j * MAX_NU * MAX_NU;
            let mut l = [0.0; MAX_NU * MAX_NU];
            l[..nu * nu].copy_from_slice(&self.lf[loff..loff + nu * nu]);
            let mut ffv = rv;
            chol_solve(&l, nu, &mut ffv);
            for a in 0..nu {
                ffv[a] = -ffv[a];
            }
            self.ff[j] = ffv;
            if j == 0 {
                break;
            }
            // p = q + A'p + sx' k.
            let goff = j * MAX_NU * MAX_NX;
            let mut pvj = [0.0; MAX_NX];
            for r in 0..nx {
                let mut v = 0.0;
                for k in 0..nx {
                    v += af[k * nx + r] * pvn[k];
                }
                for a in 0..nu {
                    v += self.sxf[goff + a * nx + r] * ffv[a];
                }
                pvj[r] = v;
            }
            self.pvf[j * MAX_NX..j * MAX_NX + nx].copy_from_slice(&pvj[..nx]);
            self.stage_state_linear(j);
        }
        // Forward pass.
        self.dx[0] = [0.0; MAX_NX];
        for j in 0..n {
            let mut du = [0.0; MAX_NU];
            let goff = j * MAX_NU * MAX_NX;
            for a in 0..nu {
                let mut v = self.ff[j][a];
                for k in 0..nx {
                    v += self.gainf[goff + a * nx + k] * self.dx[j][k];
                }
                du[a] = v;
            }
            self.du[j] = du;
            let mut next = [0.0; MAX_NX];
            for i in 0..nx {
                let mut v = 0.0;
                for k in 0..nx {
                    v += af[i * nx + k] * self.dx[j][k];
                }
                for a in 0..nu {
                    v += bf[i * nu + a] * du[a];
                }
                next[i] = v;
            }
            self.dx[j + 1] = next;
        }
        let (dx, du) = (std::mem::take(&mut self.dx), std::mem::take(&mut self.du));
        let mut dc = std::mem::take(&mut self.dc);
        self.constraints(&dx, &du, true, &mut dc);
        self.dx = dx;
        self.du = du;
        self.dc = dc;
        let (dc, rl, ru) = (&self.dc[..m], &self.rl[..m], &self.ru[..m]);
        let (rcl, ll, isl) = (&self.rcl[..m], &self.ll[..m], &self.isl[..m]);
        let (rcu, lu, isu) = (&self.rcu[..m], &self.lu[..m], &self.isu[..m]);
        let (dsl_out, dll_out) = (&mut self.dsl[..m], &mut self.dll[..m]);
        let (dsu_out, dlu_out) = (&mut self.dsu[..m], &mut self.dlu[..m]);
        for c in 0..m {
            let dsl = dc[c] + rl[c];
            let dsu = -dc[c] + ru[c];
            dsl_out[c] = dsl;
            dll_out[c] = -(rcl[c] + ll[c] * dsl) * isl[c];
            dsu_out[c] = dsu;
            dlu_out[c] = -(rcu[c] + lu[c] * dsu) * isu[c];
        }
    }

    /// Adds the quadratic state terms of stage `j` (1..=N) to the stored `P_j`: tracking,
    /// speed rows, and the torque rows' speed part (j < N).
    fn stage_state_quadratic(&mut self, j: usize) {
        let nx = self.nx;
        let off = j * MAX_NX * MAX_NX;
        for a in 0..self.nu {
            let p = self.pos_loc[a];
            self.pf[off + p * nx + p] += self.q_pos[a];
            let s = self.speed_loc[a];
            let cs = self.ci(2, j - 1, a);
            let inv = 1.0 / self.wmax[a];
            self.pf[off + s * nx + s] += self.w[cs] * inv * inv;
            if j < self.steps {
                let ct = self.ci(1, j, a);
                self.pf[off + s * nx + s] += self.w[ct] * self.ct_w[a] * self.ct_w[a];
            }
        }
    }

    /// Adds the linear state terms of stage `j` (1..=N) to the stored `p_j` (as
    /// [`Self::stage_state_quadratic`]).
    fn stage_state_linear(&mut self, j: usize) {
        let voff = j * MAX_NX;
        for a in 0..self.nu {
            let p = self.pos_loc[a];
            self.pvf[voff + p] += self.q_pos[a] * (self.x[j][p] - self.ref_pos[a]);
            let s = self.speed_loc[a];
            let cs = self.ci(2, j - 1, a);
            let inv = 1.0 / self.wmax[a];
            self.pvf[voff + s] += self.gam[cs] * inv;
            if j < self.steps {
                let ct = self.ci(1, j, a);
                self.pvf[voff + s] -= self.gam[ct] * self.ct_w[a];
            }
        }
    }

    fn group_solve(&mut self, max_iter: u32, tol: f64, deadline: &Deadline<'_>) -> QpReport {
        let (nu, n) = (self.nu, self.steps);
        for j in 0..n {
            self.u[j] = [0.0; MAX_NU];
        }
        // Bounds.
        for j in 0..n {
            for a in 0..nu {
                let (cb, ct, cs) = (self.ci(0, j, a), self.ci(1, j, a), self.ci(2, j, a));
                self.lo[cb] = -1.0;
                self.hi[cb] = 1.0;
                self.lo[ct] = -1.0;
                self.hi[ct] = 1.0;
                self.lo[cs] = -self.speed_bound[a];
                self.hi[cs] = self.speed_bound[a];
            }
        }
        self.simulate();
        let (x, u) = (std::mem::take(&mut self.x), std::mem::take(&mut self.u));
        let mut cv = std::mem::take(&mut self.c);
        self.constraints(&x, &u, false, &mut cv);
        self.x = x;
        self.u = u;
        self.c = cv;
        let mut bmax = 1.0f64;
        self.for_used(|this, c| {
            this.sl[c] = (this.c[c] - this.lo[c]).max(1.0);
            this.su[c] = (this.hi[c] - this.c[c]).max(1.0);
            this.ll[c] = 1.0;
            this.lu[c] = 1.0;
            bmax = bmax.max(this.hi[c].abs()).max(this.lo[c].abs());
        });
        let m_used = 3 * n * nu;
        let mut iterations = 0;
        let mut grad_scale = None;
        loop {
            self.simulate();
            let (x, u) = (std::mem::take(&mut self.x), std::mem::take(&mut self.u));
            let mut cv = std::mem::take(&mut self.c);
            self.constraints(&x, &u, false, &mut cv);
            self.x = x;
            self.u = u;
            self.c = cv;
            let prim;
            let mut gap = 0.0;
            let m = m_used;
            {
                let (cv, lo, hi) = (&self.c[..m], &self.lo[..m], &self.hi[..m]);
                let (sl, su) = (&self.sl[..m], &self.su[..m]);
                let (rl_out, ru_out) = (&mut self.rl[..m], &mut self.ru[..m]);
                for c in 0..m {
                    rl_out[c] = cv[c] - lo[c] - sl[c];
                    ru_out[c] = hi[c] - cv[c] - su[c];
                }
                prim = max_abs(rl_out).max(max_abs(ru_out));
            }
            for ((sl, ll), (su, lu)) in self.sl[..m]
                .iter()
                .zip(&self.ll[..m])
                .zip(self.su[..m].iter().zip(&self.lu[..m]))
            {
                gap += sl * ll + su * lu;
            }
            let mu = gap / (2 * m_used) as f64;
            // Dual residual by an adjoint pass: d/du of J - (ll - lu)'c.
            // The cost gradient is only needed for the scale, at the first iterate.
            let (dual, cost_grad) = self.dual_residual(grad_scale.is_none());
            // Scale of the dual residual: the cost gradient at the start (as ||f|| in the
            // dense backend, which is the same gradient at z = 0).
            let scale = *grad_scale.get_or_insert(cost_grad);
            if prim <= tol * (1.0 + bmax) && dual <= tol * (1.0 + scale) && mu <= tol {
                return QpReport {
                    status: QpStatus::Solved,
                    iterations,
                };
            }
            if iterations >= max_iter {
                return QpReport {
                    status: QpStatus::MaxIterations,
                    iterations,
                };
            }
            if deadline.passed() {
                return QpReport {
                    status: QpStatus::MaxTime,
                    iterations,
                };
            }
            iterations += 1;
            self.factor();
            // Predictor.
            for ((rcl, rcu), ((sl, ll), (su, lu))) in
                self.rcl[..m].iter_mut().zip(&mut self.rcu[..m]).zip(
                    self.sl[..m]
                        .iter()
                        .zip(&self.ll[..m])
                        .zip(self.su[..m].iter().zip(&self.lu[..m])),
                )
            {
                *rcl = sl * ll;
                *rcu = su * lu;
            }
            self.direction();
            let a_aff = self.max_step();
            let mut gap_aff = 0.0;
            {
                let (sl, ll, dsl, dll) =
                    (&self.sl[..m], &self.ll[..m], &self.dsl[..m], &self.dll[..m]);
                let (su, lu, dsu, dlu) =
                    (&self.su[..m], &self.lu[..m], &self.dsu[..m], &self.dlu[..m]);
                for c in 0..m {
                    gap_aff += (sl[c] + a_aff * dsl[c]) * (ll[c] + a_aff * dll[c])
                        + (su[c] + a_aff * dsu[c]) * (lu[c] + a_aff * dlu[c]);
                }
                let sigma = (gap_aff / gap).powi(3).clamp(0.0, 1.0);
                let (rcl, rcu) = (&mut self.rcl[..m], &mut self.rcu[..m]);
                for c in 0..m {
                    rcl[c] = sl[c] * ll[c] + dsl[c] * dll[c] - sigma * mu;
                    rcu[c] = su[c] * lu[c] + dsu[c] * dlu[c] - sigma * mu;
                }
            }
            self.direction();
            // Fraction to the boundary: 0.999 (0.99 took about one more iteration).
            let alpha = (0.999 * self.max_step()).min(1.0);
            for j in 0..n {
                for a in 0..nu {
                    self.u[j][a] += alpha * self.du[j][a];
                }
            }
            for (v, dv) in [
                (&mut self.sl, &self.dsl),
                (&mut self.su, &self.dsu),
                (&mut self.ll, &self.dll),
                (&mut self.lu, &self.dlu),
            ] {
                for (x, dx) in v[..m].iter_mut().zip(&dv[..m]) {
                    *x += alpha * dx;
                }
            }
            if !self.u[..n].iter().all(|v| v.iter().all(|x| x.is_finite())) {
                return QpReport {
                    status: QpStatus::NumericalError,
                    iterations,
                };
            }
        }
    }

    /// Calls `f` for every constraint of the group (contiguous: `0..3 N nu`).
    fn for_used(&mut self, mut f: impl FnMut(&mut Self, usize)) {
        for c in 0..3 * self.steps * self.nu {
            f(self, c);
        }
    }

    /// Gradient of the Lagrangian with respect to the inputs (adjoint pass); also stores
    /// the cost gradient (without constraint terms) per stage in `grad_u` for the LQR.
    /// The second value (largest cost-gradient entry) is computed only when `with_cost`
    /// (0 otherwise).
    fn dual_residual(&mut self, with_cost: bool) -> (f64, f64) {
        match (self.nx, self.nu, with_cost) {
            (2, 1, false) => self.dual_residual_dims::<2, 1, false>(),
            (4, 1, false) => self.dual_residual_dims::<4, 1, false>(),
            (6, 2, false) => self.dual_residual_dims::<6, 2, false>(),
            (_, _, false) => self.dual_residual_dims::<0, 0, false>(),
            (_, _, true) => self.dual_residual_dims::<0, 0, true>(),
        }
    }

    fn dual_residual_dims<const NXG: usize, const NUG: usize, const COST: bool>(
        &mut self,
    ) -> (f64, f64) {
        let nx = if NXG == 0 { self.nx } else { NXG };
        let nu = if NUG == 0 { self.nu } else { NUG };
        let n = self.steps;
        let mut lam = [0.0; MAX_NX]; // adjoint of the Lagrangian
        let mut lam_cost = [0.0; MAX_NX]; // adjoint of the cost only
        let mut worst = 0.0f64;
        let mut worst_cost = 0.0f64;
        for j in (0..n).rev() {
            // State terms at stage j+1.
            let mut gx = [0.0; MAX_NX];
            let mut gxc = [0.0; MAX_NX];
            let st = j + 1;
            for a in 0..nu {
                let p = self.pos_loc[a];
                let t = self.q_pos[a] * (self.x[st][p] - self.ref_pos[a]);
                gx[p] += t;
                if COST {
                    gxc[p] += t;
                }
                let s = self.speed_loc[a];
                let cs = self.ci(2, j, a);
                gx[s] -= (self.ll[cs] - self.lu[cs]) / self.wmax[a];
                if st < n {
                    let ct = self.ci(1, st, a);
                    gx[s] += (self.ll[ct] - self.lu[ct]) * self.ct_w[a];
                }
            }
            let mut nl = [0.0; MAX_NX];
            let mut nlc = [0.0; MAX_NX];
            for i in 0..nx {
                nl[i] = gx[i] + lam[i];
                if COST {
                    nlc[i] = gxc[i] + lam_cost[i];
                }
            }
            // d/du_j.
            for a in 0..nu {
                let mut g = 0.0;
                let mut gc = 0.0;
                for k in 0..nx {
                    g += self.b[k][a] * nl[k];
                    if COST {
                        gc += self.b[k][a] * nlc[k];
                    }
                }
                let own = self.r_in[a] * (self.u[j][a] - self.u_target[a]);
                g += own;
                gc += own;
                let (cb, ct) = (self.ci(0, j, a), self.ci(1, j, a));
                g -= self.ll[cb] - self.lu[cb];
                g -= (self.ll[ct] - self.lu[ct]) * self.ct_v[a];
                worst = worst.max(g.abs());
                worst_cost = worst_cost.max(gc.abs());
                self.grad_u[j][a] = own;
            }
            // Propagate adjoints: lam_j = A' nl.
            for c in 0..nx {
                let mut v = 0.0;
                let mut vc = 0.0;
                for k in 0..nx {
                    v += self.a[k][c] * nl[k];
                    if COST {
                        vc += self.a[k][c] * nlc[k];
                    }
                }
                lam[c] = v;
                lam_cost[c] = vc;
            }
        }
        (worst, worst_cost)
    }

    fn max_step(&self) -> f64 {
        let m = 3 * self.steps * self.nu;
        // Largest rate -dv/v over all entries (branch-free, in lanes so that it
        // vectorizes; a maximum is exact, so the lane order does not change the result).
        const LANES: usize = 8;
        let mut rate = [0.0f64; LANES];
        for (v, dv) in [
            (&self.sl, &self.dsl),
            (&self.su, &self.dsu),
            (&self.ll, &self.dll),
            (&self.lu, &self.dlu),
        ] {
            let (v, dv) = (&v[..m], &dv[..m]);
            let mut vc = v.chunks_exact(LANES);
            let mut dc = dv.chunks_exact(LANES);
            for (x, dx) in (&mut vc).zip(&mut dc) {
                for l in 0..LANES {
                    let r = -dx[l] / x[l];
                    rate[l] = if r > rate[l] { r } else { rate[l] };
                }
            }
            for (x, dx) in vc.remainder().iter().zip(dc.remainder()) {
                let r = -dx / x;
                rate[0] = if r > rate[0] { r } else { rate[0] };
            }
        }
        let worst = rate.iter().fold(0.0f64, |a, &r| if r > a { r } else { a });
        // The iterate stays interior (v > 0), so a rate of at most 1 allows the full step.
        if worst > 1.0 { 1.0 / worst } else { 1.0 }
    }

    /// Solves the step's QP group by group; returns the worst group's report.
    pub fn solve(
        &mut self,
        problem: &QpProblem<'_>,
        max_iter: u32,
        tol: f64,
        deadline: &Deadline<'_>,
    ) -> (QpReport, usize) {
        let (gs, count) = groups(&problem.step.model.ad, &problem.step.model.bd);
        let mut iterations = 0;
        for g in gs.iter().take(count) {
            self.load(g, problem);
            let rep = self.group_solve(max_iter, tol, deadline);
            iterations = iterations.max(rep.iterations);
            if !rep.status.is_solved() {
                return (
                    QpReport {
                        status: rep.status,
                        iterations,
                    },
                    count,
                );
            }
            for (la, &ga) in g.inputs[..g.nu].iter().enumerate() {
                for j in 0..self.steps {
                    self.z[ga * self.steps + j] = self.u[j][la];
                }
            }
        }
        (
            QpReport {
                status: QpStatus::Solved,
                iterations,
            },
            count,
        )
    }
}

/// Solves `L L' x = rhs` in place for a lower-triangular `nu x nu` factor (row-major)
/// stored with the reciprocals of its diagonal.
#[inline(always)]
fn chol_solve(l: &[f64; MAX_NU * MAX_NU], nu: usize, rhs: &mut [f64; MAX_NU]) {
    for r in 0..nu {
        let mut v = rhs[r];
        for p in 0..r {
            v -= l[r * nu + p] * rhs[p];
        }
        rhs[r] = v * l[r * nu + r];
    }
    for r in (0..nu).rev() {
        let mut v = rhs[r];
        for p in (r + 1)..nu {
            v -= l[p * nu + r] * rhs[p];
        }
        rhs[r] = v * l[r * nu + r];
    }
}

/// Largest magnitude in `v` (branch-free lanes; a maximum is exact, so the lane order does
/// not change the result).
fn max_abs(v: &[f64]) -> f64 {
    const LANES: usize = 8;
    let mut acc = [0.0f64; LANES];
    let mut chunks = v.chunks_exact(LANES);
    for ch in &mut chunks {
        for l in 0..LANES {
            let a = ch[l].abs();
            acc[l] = if a > acc[l] { a } else { acc[l] };
        }
    }
    for x in chunks.remainder() {
        let a = x.abs();
        acc[0] = if a > acc[0] { a } else { acc[0] };
    }
    acc.iter().fold(0.0f64, |m, &a| if a > m { a } else { m })
}
