//! The cord as an XPBD rod: particles, an exact (direct) distance solve along the chain,
//! bending, contacts and velocity-level friction.

use crate::geom::{closest_param, CapsuleHit, Obb, Vec3};

/// Particle state of the cord and the solver's scratch space.
#[derive(Clone, Debug)]
pub struct Cable {
    /// Particle positions (m); particle 0 is the fixed end.
    pub x: Vec<Vec3>,
    /// Particle velocities (m/s).
    pub v: Vec<Vec3>,
    /// Inverse masses (1/kg); 0 marks a fixed particle.
    pub w: Vec<f64>,
    prev: Vec<Vec3>,
    /// Rest length of every segment (m).
    pub rest: f64,
    /// Capsule radius (m).
    pub radius: f64,
    mass: f64,
    // Scratch for the direct solve, kept to avoid allocating per substep.
    n: Vec<Vec3>,
    rhs: Vec<f64>,
    diag: Vec<f64>,
    off: Vec<f64>,
    cp: Vec<f64>,
    inv: Vec<f64>,
    lambda: Vec<f64>,
    /// Sum of contact corrections per particle this substep (drives friction).
    contact: Vec<Vec3>,
    /// Whether the particle touched a rigid body (clip, finger) this substep.
    touched: Vec<bool>,
    w_saved: Vec<f64>,
    // Scratch for the direct bending solve (LDL^T of the pentadiagonal system).
    bd: Vec<f64>,
    bl1: Vec<f64>,
    bl2: Vec<f64>,
    by: Vec<Vec3>,
    // What the bending factorisation was made for: it depends on the masses and the
    // compliance only, which change when the cord is grasped or released, not per substep.
    bend_w: Vec<f64>,
    bend_alpha: f64,
}

impl Cable {
    /// A cord whose particles sit along `points` (already resampled at `rest` spacing).
    pub fn new(points: Vec<Vec3>, rest: f64, radius: f64, particle_mass: f64) -> Self {
        let np = points.len();
        let m = np.saturating_sub(1);
        let mut w = vec![1.0 / particle_mass; np];
        w[0] = 0.0;
        Self {
            v: vec![Vec3::zeros(); np],
            prev: points.clone(),
            x: points,
            w,
            rest,
            radius,
            mass: particle_mass,
            n: vec![Vec3::zeros(); m],
            rhs: vec![0.0; m],
            diag: vec![0.0; m],
            off: vec![0.0; m],
            cp: vec![0.0; m],
            inv: vec![0.0; m],
            lambda: vec![0.0; m],
            contact: vec![Vec3::zeros(); np],
            touched: vec![false; np],
            w_saved: Vec::with_capacity(np),
            bd: vec![0.0; np],
            bl1: vec![0.0; np],
            bl2: vec![0.0; np],
            by: vec![Vec3::zeros(); np],
            bend_w: Vec::new(),
            bend_alpha: f64::NAN,
        }
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether the cord has no particles.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Mass of one particle (kg).
    pub fn particle_mass(&self) -> f64 {
        self.mass
    }

    /// Integrates gravity and damping and predicts positions.
    pub fn predict(&mut self, h: f64, gravity: f64, damping: f64) {
        let keep = 1.0 / (1.0 + damping * h);
        for i in 0..self.x.len() {
            self.prev[i] = self.x[i];
            self.contact[i] = Vec3::zeros();
            self.touched[i] = false;
            if self.w[i] > 0.0 {
                let v = &mut self.v[i];
                v.z -= gravity * h;
                *v *= keep;
                self.x[i] += *v * h;
            }
        }
    }

    /// Solves every distance constraint of the chain at once (one Newton step of the
    /// tridiagonal system J W J^T lambda = -C). Gauss-Seidel cannot keep a long, friction-held
    /// cord inextensible; this does in one pass. The factorisation is kept for
    /// [`Cable::resolve_distances`].
    pub fn solve_distances(&mut self, alpha_tilde: f64) {
        let m = self.n.len();
        if m == 0 {
            return;
        }
        for i in 0..m {
            let d = self.x[i + 1] - self.x[i];
            let len = d.norm();
            self.n[i] = if len > 1e-12 {
                d * (1.0 / len)
            } else {
                Vec3::z()
            };
            self.rhs[i] = self.rest - len;
            self.diag[i] = self.w[i] + self.w[i + 1] + alpha_tilde;
        }
        for i in 0..m - 1 {
            self.off[i] = -self.w[i + 1] * self.n[i].dot(&self.n[i + 1]);
        }
        self.factor();
        self.substitute_and_apply();
    }

    /// A final length solve in which particles that touched a clip or finger this substep
    /// count as `heavier` times their mass: the free cord takes up the length correction, so
    /// the solve neither re-stretches the cord nor drags it back into what it touches (mass
    /// scaling, as for stacks in position-based dynamics).
    pub fn solve_distances_contacts_heavy(&mut self, alpha_tilde: f64, heavier: f64) {
        self.w_saved.clone_from(&self.w);
        for (w, &t) in self.w.iter_mut().zip(&self.touched) {
            if t {
                *w /= heavier;
            }
        }
        self.solve_distances(alpha_tilde);
        std::mem::swap(&mut self.w, &mut self.w_saved);
    }

    /// Another pass on the lengths within the same substep, reusing the last factorisation
    /// (a modified Newton step: positions moved by micrometres since, so the Jacobian barely
    /// changed). Costs a third of a full solve.
    pub fn resolve_distances(&mut self) {
        let m = self.n.len();
        for i in 0..m {
            self.rhs[i] = self.rest - (self.x[i + 1] - self.x[i]).norm();
        }
        self.substitute_and_apply();
    }

    /// Twisted LU factorisation of the tridiagonal matrix: eliminated from both ends towards
    /// the middle row `m / 2`, so that two independent dependency chains run side by side
    /// (the sweep is latency-bound; this halves its length).
    fn factor(&mut self) {
        let m = self.n.len();
        let k = m / 2;
        let (diag, off) = (&self.diag[..m], &self.off[..m]);
        let (inv, cp) = (&mut self.inv[..m], &mut self.cp[..m]);
        // The previous row's value is carried in a local: reading it back from memory would put
        // store-to-load forwarding on the critical path.
        let (mut cp_top, mut cp_bottom) = (0.0, 0.0);
        for t in 0..k {
            let i = t;
            let prev = if i > 0 { off[i - 1] * cp_top } else { 0.0 };
            inv[i] = 1.0 / (diag[i] - prev);
            cp_top = off[i] * inv[i];
            cp[i] = cp_top;
            let j = m - 1 - t;
            if j > k {
                let next = if j + 1 < m { off[j] * cp_bottom } else { 0.0 };
                inv[j] = 1.0 / (diag[j] - next);
                cp_bottom = off[j - 1] * inv[j];
                cp[j] = cp_bottom;
            }
        }
        let mut d = diag[k];
        if k > 0 {
            d -= off[k - 1] * cp[k - 1];
        }
        if k + 1 < m {
            d -= off[k] * cp[k + 1];
        }
        inv[k] = 1.0 / d;
    }

    /// Solves with the factorisation for the current `rhs` and moves the particles.
    fn substitute_and_apply(&mut self) {
        let m = self.n.len();
        if m == 0 {
            return;
        }
        let k = m / 2;
        let (rhs, off, inv, cp) = (
            &self.rhs[..m],
            &self.off[..m],
            &self.inv[..m],
            &self.cp[..m],
        );
        let l = &mut self.lambda[..m];
        let (mut top, mut bottom) = (0.0, 0.0);
        for t in 0..k {
            let i = t;
            let prev = if i > 0 { off[i - 1] * top } else { 0.0 };
            top = (rhs[i] - prev) * inv[i];
            l[i] = top;
            let j = m - 1 - t;
            if j > k {
                let next = if j + 1 < m { off[j] * bottom } else { 0.0 };
                bottom = (rhs[j] - next) * inv[j];
                l[j] = bottom;
            }
        }
        let mut r = rhs[k];
        if k > 0 {
            r -= off[k - 1] * l[k - 1];
        }
        if k + 1 < m {
            r -= off[k] * l[k + 1];
        }
        l[k] = r * inv[k];
        let (mut down, mut up) = (l[k], l[k]);
        for t in 1..=k.max(m - 1 - k) {
            if t <= k {
                let i = k - t;
                down = l[i] - cp[i] * down;
                l[i] = down;
            }
            let j = k + t;
            if j < m {
                up = l[j] - cp[j] * up;
                l[j] = up;
            }
        }
        for j in 0..self.x.len() {
            let wj = self.w[j];
            if wj == 0.0 {
                continue;
            }
            let mut dx = Vec3::zeros();
            if j > 0 {
                dx += self.n[j - 1] * self.lambda[j - 1];
            }
            if j < m {
                dx -= self.n[j] * self.lambda[j];
            }
            self.x[j] += dx * wj;
        }
    }

    /// Solves every bending constraint of the chain at once: the constraint
    /// `x[i-1] - 2 x[i] + x[i+1] = 0` is linear, so one XPBD step with the full system
    /// `(J W J^T + alpha) dl = -C` (pentadiagonal, the same for x, y and z) is the exact
    /// implicit step of the bending energy, whatever the substep: no Gauss-Seidel sweep whose
    /// effective stiffness depends on how many substeps it gets.
    pub fn solve_bending(&mut self, alpha_tilde: f64) {
        let np = self.x.len();
        if np < 3 || !alpha_tilde.is_finite() {
            return; // no bending constraint, or no bending stiffness
        }
        let m = np - 2; // constraint j couples particles j, j + 1, j + 2
        if self.bend_alpha != alpha_tilde || self.bend_w != self.w {
            self.factor_bending(alpha_tilde);
        }
        let (d, l1, l2, y) = (&self.bd, &self.bl1, &self.bl2, &mut self.by);
        for j in 0..m {
            let c = self.x[j] - self.x[j + 1] * 2.0 + self.x[j + 2];
            let mut yj = -c;
            if j >= 2 {
                yj -= y[j - 2] * l2[j];
            }
            if j >= 1 {
                yj -= y[j - 1] * l1[j];
            }
            y[j] = yj;
        }
        // Back substitution in place: y becomes the multipliers.
        for j in (0..m).rev() {
            let mut z = y[j] / d[j];
            if j + 1 < m {
                z -= y[j + 1] * l1[j + 1];
            }
            if j + 2 < m {
                z -= y[j + 2] * l2[j + 2];
            }
            y[j] = z;
        }
        let w = &self.w;
        for j in 0..m {
            let dl = y[j];
            self.x[j] += dl * w[j];
            self.x[j + 1] -= dl * (2.0 * w[j + 1]);
            self.x[j + 2] += dl * w[j + 2];
        }
    }

    /// LDL^T factorisation of the bending system for the current masses and `alpha_tilde`.
    fn factor_bending(&mut self, alpha_tilde: f64) {
        let m = self.x.len() - 2;
        let w = &self.w;
        let (d, l1, l2) = (&mut self.bd, &mut self.bl1, &mut self.bl2);
        for j in 0..m {
            let (wa, wb, wc) = (w[j], w[j + 1], w[j + 2]);
            let a_jj = wa + 4.0 * wb + wc + alpha_tilde;
            // Row j's entries left of the diagonal: (j, j-1) shares particles j and j + 1,
            // (j, j-2) shares particle j.
            let a_j1 = if j >= 1 { -2.0 * (wa + wb) } else { 0.0 };
            let a_j2 = if j >= 2 { wa } else { 0.0 };
            let mut dj = a_jj;
            l2[j] = 0.0;
            l1[j] = 0.0;
            if j >= 2 {
                l2[j] = a_j2 / d[j - 2];
                dj -= l2[j] * l2[j] * d[j - 2];
            }
            if j >= 1 {
                let l2_prev = if j >= 2 {
                    l2[j] * d[j - 2] * l1[j - 1]
                } else {
                    0.0
                };
                l1[j] = (a_j1 - l2_prev) / d[j - 1];
                dj -= l1[j] * l1[j] * d[j - 1];
            }
            d[j] = dj;
        }
        self.bend_w.clone_from(&self.w);
        self.bend_alpha = alpha_tilde;
    }

    /// Keeps every particle above the table (z = radius at rest). Returns whether any touched.
    pub fn project_table(&mut self) -> bool {
        let r = self.radius;
        let mut any = false;
        for i in 0..self.x.len() {
            if self.w[i] > 0.0 && self.x[i].z < r {
                let d = r - self.x[i].z;
                self.x[i].z = r;
                self.contact[i].z += d;
                any = true;
            }
        }
        any
    }

    /// Axis-aligned bounds of every segment's capsule, written into `out`.
    pub fn segment_bounds(&self, out: &mut Vec<(Vec3, Vec3)>) {
        let r = Vec3::repeat(self.radius);
        out.clear();
        out.extend(
            self.x
                .windows(2)
                .map(|p| (p[0].inf(&p[1]) - r, p[0].sup(&p[1]) + r)),
        );
    }

    /// Pushes segment `k` out of `obb` (capsule against box); `alpha_tilde` > 0 makes the
    /// contact compliant. Returns whether it touched.
    #[inline]
    pub fn collide_segment(&mut self, k: usize, obb: &Obb, alpha_tilde: f64) -> bool {
        match obb.capsule_contact(&self.x[k], &self.x[k + 1], self.radius) {
            Some(hit) => {
                self.push_segment(k, &hit, alpha_tilde);
                true
            }
            None => false,
        }
    }

    /// Like [`Cable::collide_segment`] with a compliance that depends on the side touched:
    /// `alpha_below` when the box pushes the segment down (the segment is under it; `None`:
    /// such contacts are left to another constraint), `alpha_other` otherwise.
    #[inline]
    pub fn collide_segment_sided(
        &mut self,
        k: usize,
        obb: &Obb,
        alpha_other: f64,
        alpha_below: Option<f64>,
    ) -> bool {
        match obb.capsule_contact(&self.x[k], &self.x[k + 1], self.radius) {
            Some(hit) => {
                let alpha = if hit.normal.z < -0.3 {
                    alpha_below
                } else {
                    Some(alpha_other)
                };
                if let Some(alpha) = alpha {
                    self.push_segment(k, &hit, alpha);
                }
                true
            }
            None => false,
        }
    }

    /// Pushes segment `k` out along `hit` with a multiplier of at most `max_lambda` (a contact
    /// that yields above a force); returns the multiplier used.
    pub fn push_segment_capped(
        &mut self,
        k: usize,
        hit: &CapsuleHit,
        alpha_tilde: f64,
        max_lambda: f64,
    ) -> f64 {
        if max_lambda <= 0.0 {
            return 0.0;
        }
        let Some(dl) = self.contact_multiplier(k, hit, alpha_tilde) else {
            return 0.0;
        };
        let dl = dl.min(max_lambda);
        self.push_by(k, hit, dl);
        dl
    }

    fn push_segment(&mut self, k: usize, hit: &CapsuleHit, alpha_tilde: f64) {
        if let Some(dl) = self.contact_multiplier(k, hit, alpha_tilde) {
            self.push_by(k, hit, dl);
        }
    }

    /// The XPBD multiplier that would push segment `k` out of `hit`; `None` if both its
    /// particles are fixed.
    fn contact_multiplier(&self, k: usize, hit: &CapsuleHit, alpha_tilde: f64) -> Option<f64> {
        let (ga, gb) = (1.0 - hit.t, hit.t);
        let weff = ga * ga * self.w[k] + gb * gb * self.w[k + 1];
        (weff != 0.0).then(|| hit.depth / (weff + alpha_tilde))
    }

    fn push_by(&mut self, k: usize, hit: &CapsuleHit, dl: f64) {
        let (wa, wb) = (self.w[k], self.w[k + 1]);
        let (ga, gb) = (1.0 - hit.t, hit.t);
        let da = hit.normal * (ga * wa * dl);
        let db = hit.normal * (gb * wb * dl);
        self.x[k] += da;
        self.x[k + 1] += db;
        self.contact[k] += da;
        self.contact[k + 1] += db;
        self.touched[k] |= ga > 0.0;
        self.touched[k + 1] |= gb > 0.0;
    }

    /// Coulomb friction at position level: a particle that touched something this substep
    /// keeps none of its tangential displacement when that is within `mu_s` times the
    /// contact's normal correction (it sticks: a cord held by static friction does not creep),
    /// and loses `mu_k` times the correction of it otherwise (it slides). Done on positions,
    /// not velocities, so that what sticks does not move.
    pub fn apply_friction(&mut self, mu_s: f64, mu_k: f64) {
        for i in 0..self.x.len() {
            if self.w[i] == 0.0 {
                continue;
            }
            let c = self.contact[i];
            // Most contacts are the table alone: its normal is +z, no square root needed.
            let (n, cn) = if c.x == 0.0 && c.y == 0.0 {
                (Vec3::z(), c.z)
            } else {
                let cn = c.norm();
                (c / cn.max(1e-300), cn)
            };
            if cn <= 1e-15 {
                continue;
            }
            let d = self.x[i] - self.prev[i];
            let dt = d - n * d.dot(&n);
            let t2 = dt.norm_squared();
            let stick = mu_s * cn;
            if t2 <= stick * stick {
                self.x[i] -= dt;
            } else {
                self.x[i] -= dt * (mu_k * cn / t2.sqrt()).min(1.0);
            }
        }
    }

    /// Velocities from this substep's displacements (fixed particles stay at rest).
    pub fn update_velocities(&mut self, h: f64) {
        let inv_h = 1.0 / h;
        for i in 0..self.x.len() {
            self.v[i] = if self.w[i] == 0.0 {
                Vec3::zeros()
            } else {
                (self.x[i] - self.prev[i]) * inv_h
            };
        }
    }

    /// Segment index and fraction for arc length `s` (m) from the fixed end.
    pub fn locate(&self, s: f64) -> (usize, f64) {
        let m = self.x.len() - 1;
        let f = (s / self.rest).clamp(0.0, m as f64);
        let k = (f.floor() as usize).min(m - 1);
        (k, f - k as f64)
    }

    /// The material point at arc length `s`.
    pub fn point_at(&self, s: f64) -> Vec3 {
        let (k, t) = self.locate(s);
        self.x[k] * (1.0 - t) + self.x[k + 1] * t
    }

    /// The unit tangent at arc length `s`, pointing away from the fixed end.
    pub fn tangent_at(&self, s: f64) -> Vec3 {
        let (k, _) = self.locate(s);
        (self.x[k + 1] - self.x[k])
            .try_normalize(1e-12)
            .unwrap_or_else(Vec3::x)
    }

    /// Moves the material point at `s` by the impulse-like correction `dl` (XPBD multiplier
    /// vector), split over its segment's two particles.
    pub fn apply_point_correction(&mut self, s: f64, dl: &Vec3) {
        let (k, t) = self.locate(s);
        self.x[k] += dl * ((1.0 - t) * self.w[k]);
        self.x[k + 1] += dl * (t * self.w[k + 1]);
    }

    /// Generalised inverse mass of the material point at `s`.
    pub fn point_inv_mass(&self, s: f64) -> f64 {
        let (k, t) = self.locate(s);
        (1.0 - t) * (1.0 - t) * self.w[k] + t * t * self.w[k + 1]
    }

    /// Total arc length (m).
    pub fn arc_length(&self) -> f64 {
        self.rest * (self.x.len() - 1) as f64
    }

    /// The point of the cord closest to `p`: (arc length, point, distance).
    pub fn closest_point(&self, p: &Vec3) -> (f64, Vec3, f64) {
        let mut best = (0.0, self.x[0], f64::INFINITY);
        for k in 0..self.x.len() - 1 {
            let t = closest_param(&self.x[k], &self.x[k + 1], p);
            let q = self.x[k] * (1.0 - t) + self.x[k + 1] * t;
            let d = (q - p).norm();
            if d < best.2 {
                best = ((k as f64 + t) * self.rest, q, d);
            }
        }
        best
    }

    /// Kinetic energy (J).
    pub fn kinetic_energy(&self) -> f64 {
        self.v
            .iter()
            .zip(&self.w)
            .filter(|(_, &w)| w > 0.0)
            .map(|(v, _)| 0.5 * self.mass * v.norm_squared())
            .sum()
    }

    /// Largest relative deviation of a segment from its rest length.
    pub fn max_strain(&self) -> f64 {
        self.x
            .windows(2)
            .map(|p| ((p[1] - p[0]).norm() - self.rest).abs() / self.rest)
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight(n: usize, rest: f64) -> Cable {
        let pts = (0..n)
            .map(|i| Vec3::new(i as f64 * rest, 0.0, 0.5))
            .collect();
        Cable::new(pts, rest, 0.003, 0.0005)
    }

    #[test]
    fn direct_solve_restores_lengths_in_one_pass() {
        let mut c = straight(41, 0.0125);
        // Stretch every segment by 2 % and bend the chain: far more violation than a substep
        // ever leaves (micrometres).
        for (i, p) in c.x.iter_mut().enumerate() {
            p.x *= 1.02;
            p.y = 0.03 * (i as f64 * 0.15).sin();
        }
        c.solve_distances(1e-8 / 2.5e-7);
        c.solve_distances(1e-8 / 2.5e-7);
        assert!(c.max_strain() < 1e-3, "strain {}", c.max_strain());
        assert_eq!(
            c.x[0],
            Vec3::new(0.0, 0.0, 0.5),
            "the fixed end must not move"
        );
    }

    /// The twisted factorisation must give exactly the multipliers of a dense solve, for odd
    /// and even constraint counts and with a fixed particle inside the chain.
    #[test]
    #[allow(clippy::needless_range_loop)] // textbook elimination reads best with indices
    fn twisted_solve_matches_dense_elimination() {
        for n in [2usize, 3, 4, 7, 8, 9] {
            let pts: Vec<Vec3> = (0..n)
                .map(|i| {
                    Vec3::new(
                        i as f64 * 0.013,
                        0.004 * (i as f64 * 1.3).sin(),
                        0.002 * (i as f64).cos(),
                    )
                })
                .collect();
            let mut c = Cable::new(pts, 0.0125, 0.003, 0.0005);
            if n > 4 {
                c.w[3] = 0.0;
            }
            c.w[n - 1] = 700.0;
            let alpha = 0.04;
            let m = n - 1;
            // Dense reference.
            let mut a = vec![vec![0.0; m]; m];
            let mut b = vec![0.0; m];
            let nn: Vec<Vec3> = (0..m).map(|i| (c.x[i + 1] - c.x[i]).normalize()).collect();
            for i in 0..m {
                a[i][i] = c.w[i] + c.w[i + 1] + alpha;
                if i + 1 < m {
                    a[i][i + 1] = -c.w[i + 1] * nn[i].dot(&nn[i + 1]);
                    a[i + 1][i] = a[i][i + 1];
                }
                b[i] = c.rest - (c.x[i + 1] - c.x[i]).norm();
            }
            for col in 0..m {
                for row in col + 1..m {
                    let f = a[row][col] / a[col][col];
                    for k in col..m {
                        a[row][k] -= f * a[col][k];
                    }
                    b[row] -= f * b[col];
                }
            }
            let mut want = vec![0.0; m];
            for row in (0..m).rev() {
                let s: f64 = (row + 1..m).map(|k| a[row][k] * want[k]).sum();
                want[row] = (b[row] - s) / a[row][row];
            }
            c.solve_distances(alpha);
            for i in 0..m {
                assert!(
                    (c.lambda[i] - want[i]).abs() <= 1e-12 * want[i].abs().max(1e-9),
                    "n={n} i={i}: {} vs {}",
                    c.lambda[i],
                    want[i]
                );
            }
        }
    }

    #[test]
    fn bending_straightens_a_kink() {
        let mut c = straight(11, 0.0125);
        c.x[5].y = 0.005;
        let before = (c.x[4] - c.x[5] * 2.0 + c.x[6]).norm();
        for _ in 0..50 {
            c.solve_bending(10.0);
            c.solve_distances(0.04);
        }
        let after = (c.x[4] - c.x[5] * 2.0 + c.x[6]).norm();
        assert!(after < 0.2 * before, "{before} -> {after}");
    }

    fn curvature(c: &Cable, j: usize) -> Vec3 {
        c.x[j] - c.x[j + 1] * 2.0 + c.x[j + 2]
    }

    /// The direct bending solve is the exact XPBD step of the linear constraints: afterwards
    /// every constraint equals `-alpha * lambda` (and 0 for a rigid cord), checked against the
    /// multipliers it solved for, on a cord with a fixed end and a heavier middle.
    #[test]
    fn direct_bending_solve_satisfies_the_xpbd_equations() {
        for alpha in [0.0, 0.3, 40.0] {
            let mut c = straight(12, 0.0125);
            for (i, p) in c.x.iter_mut().enumerate() {
                p.y = 0.004 * ((i * 7 % 5) as f64 - 2.0);
                p.z = 0.002 * ((i * 3 % 4) as f64);
            }
            c.w[6] *= 0.25;
            c.solve_bending(alpha);
            for j in 0..c.len() - 2 {
                let r = curvature(&c, j) + c.by[j] * alpha;
                assert!(
                    r.norm() < 1e-12,
                    "alpha {alpha}, constraint {j}: residual {r:?}"
                );
            }
        }
    }

    /// The bending factorisation is reused across substeps; a grasp (a particle's mass set
    /// to infinite) or another compliance must refactor it: each solve equals that of a cord
    /// that never solved before.
    #[test]
    fn reused_bending_factorisation_follows_mass_and_compliance_changes() {
        let kinked = || {
            let mut c = straight(12, 0.0125);
            for (i, p) in c.x.iter_mut().enumerate() {
                p.y = 0.004 * ((i * 7 % 5) as f64 - 2.0);
            }
            c
        };
        let mut reused = kinked();
        reused.solve_bending(0.3);
        for (grasped, alpha) in [(None, 0.3), (Some(6), 0.3), (Some(6), 2.0), (None, 2.0)] {
            let mut fresh = Cable::new(reused.x.clone(), 0.0125, 0.003, 0.0005);
            for c in [&mut reused, &mut fresh] {
                c.w = vec![1.0 / 0.0005; c.len()];
                c.w[0] = 0.0;
                if let Some(k) = grasped {
                    c.w[k] = 0.0;
                }
                c.solve_bending(alpha);
            }
            assert_eq!(reused.x, fresh.x, "grasped {grasped:?}, alpha {alpha}");
        }
    }

    #[test]
    fn static_friction_holds_a_slow_slide() {
        let mut c = straight(3, 0.0125);
        for p in &mut c.x {
            p.z = 0.003;
        }
        c.v[1] = Vec3::new(0.001, 0.0, 0.0);
        let x0 = c.x[1];
        c.predict(5e-4, 9.81, 0.0);
        c.project_table();
        c.apply_friction(0.6, 0.5);
        c.update_velocities(5e-4);
        assert_eq!(
            c.x[1].x, x0.x,
            "a sticking particle does not move along the table"
        );
        assert_eq!(
            c.v[1].x, 0.0,
            "mu_s g h = 2.9 mm/s exceeds 1 mm/s: must stick"
        );
    }

    #[test]
    fn locate_and_closest_agree() {
        let c = straight(11, 0.01);
        let (s, q, d) = c.closest_point(&Vec3::new(0.0333, 0.01, 0.5));
        assert!((s - 0.0333).abs() < 1e-12 && (d - 0.01).abs() < 1e-12);
        assert!((c.point_at(s) - q).norm() < 1e-12);
    }
}
