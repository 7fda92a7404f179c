//! Kinetic repair, addition and removal against a build from scratch: the
//! regular triangulation of a point set is unique under the predicates'
//! symbolic perturbation, so after every change the tetrahedra (finite and
//! infinite) and the hidden points must be exactly those of
//! `Regular::build` on the same points. Inputs: random points, rigid
//! clusters of overlapping spheres (the covering spheres of particles),
//! jittered lattices that start massively cospherical, far offsets, weights
//! over fourteen decades, and weights that change (points hidden and
//! uncovered).

use glam::{DQuat, DVec3};
use proptest::prelude::*;
use spherodem::triangulation::predicates::{
    WeightedPoint, orient_slack, orient3d, power_slack, power_test,
};
use spherodem::triangulation::regular::{INFINITE, Regular, RepairCounters};

/// A small deterministic generator.
struct Rng(u64);

impl Rng {
    fn unit(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn centred(&mut self) -> DVec3 {
        DVec3::new(self.unit(), self.unit(), self.unit()) - 0.5
    }
}

fn wp(point: DVec3, weight: f64) -> WeightedPoint {
    WeightedPoint { point, weight }
}

/// The triangulation as sorted vertex sets, and which points are hidden.
fn canonical(t: &Regular) -> (Vec<[u32; 4]>, Vec<bool>) {
    let mut tets: Vec<[u32; 4]> = t
        .tets()
        .map(|x| {
            let mut v = x.v;
            v.sort_unstable();
            v
        })
        .collect();
    tets.sort_unstable();
    let hidden = (0..t.points().len()).map(|i| t.is_hidden(i)).collect();
    (tets, hidden)
}

/// Orientation and local regularity of every finite tetrahedron, checked
/// directly (not through the build).
fn assert_regular(t: &Regular) {
    let pts = t.points();
    let tets: Vec<_> = t.tets().copied().collect();
    for tet in tets.iter().filter(|x| !x.is_infinite()) {
        let p = tet.v.map(|x| pts[x as usize].point);
        assert_eq!(
            orient3d(p[0], p[1], p[2], p[3]),
            1,
            "tetrahedron not positive"
        );
    }
    for tet in tets.iter().filter(|x| !x.is_infinite()) {
        for u in tets
            .iter()
            .filter(|u| u.v.iter().filter(|x| tet.v.contains(x)).count() == 3)
        {
            let e = u.v.iter().copied().find(|x| !tet.v.contains(x)).unwrap();
            if e != INFINITE {
                let r = |x: u32| (pts[x as usize], x as u64);
                assert_eq!(power_test(tet.v.map(r), r(e)), -1, "facet not regular");
            }
        }
    }
}

/// Move `points` by `step` for `steps` steps, repairing each time and
/// comparing with a build; returns the repair counters.
fn follow(
    points: Vec<WeightedPoint>,
    steps: usize,
    step: impl FnMut(usize, &mut [WeightedPoint]),
) -> RepairCounters {
    follow_with(points, steps, true, step)
}

/// [`follow`], with or without budgets.
fn follow_with(
    mut points: Vec<WeightedPoint>,
    steps: usize,
    budgets: bool,
    mut step: impl FnMut(usize, &mut [WeightedPoint]),
) -> RepairCounters {
    let mut t = Regular::build(&points).expect("3D input");
    t.keep_budgets(budgets);
    for s in 0..steps {
        step(s, &mut points);
        let _ = t.move_to(&points).expect("finite points");
        let fresh = Regular::build(&points).expect("3D input");
        assert_eq!(
            canonical(&t),
            canonical(&fresh),
            "step {s}: repair differs from a build"
        );
    }
    assert_regular(&t);
    let c = t.repair_counters();
    println!("{c:?}");
    c
}

/// Four far weightless points around the unit cube: a fixed convex hull.
fn enclosed(mut points: Vec<WeightedPoint>, centre: DVec3, reach: f64) -> Vec<WeightedPoint> {
    let turn = DQuat::from_euler(glam::EulerRot::XYZ, 0.3, 0.7, 1.1);
    for u in [
        DVec3::new(1.0, 1.0, 1.0),
        DVec3::new(1.0, -1.0, -1.0),
        DVec3::new(-1.0, 1.0, -1.0),
        DVec3::new(-1.0, -1.0, 1.0),
    ] {
        points.insert(0, wp(centre + turn * u.normalize() * 10.0 * reach, 0.0));
    }
    points
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Random weighted points jiggling by up to 2 % of their spacing per
    /// step, with and without a fixed enclosing hull, near the origin and
    /// offset by 1e4, with budgets and without.
    #[test]
    fn random_points_repair_to_the_build(
        seed in 1u64..u64::MAX,
        n in 20usize..160,
        enclose in any::<bool>(),
        far in any::<bool>(),
        budgets in any::<bool>(),
    ) {
        let mut rng = Rng(seed);
        let offset = if far { DVec3::new(1e4, -1e4, 1e4) } else { DVec3::ZERO };
        let spacing = 1.0 / (n as f64).cbrt();
        let points: Vec<_> = (0..n)
            .map(|_| wp(offset + rng.centred(), 0.1 * spacing * spacing * rng.unit()))
            .collect();
        let points = if enclose { enclosed(points, offset, 1.0) } else { points };
        let fixed = if enclose { 4 } else { 0 };
        let c = follow_with(points, 30, budgets, |_, p| {
            for q in &mut p[fixed..] {
                q.point += rng.centred() * 0.04 * spacing;
            }
        });
        if enclose {
            // With the hull fixed, motion this small is repaired by flips.
            prop_assert!(c.rebuilds <= 3, "{} rebuilds in 30 steps", c.rebuilds);
        }
        prop_assert!(c.flips() > 0 || c.rebuilds > 0);
    }

    /// Rigid clusters of four overlapping spheres (a particle's covering
    /// spheres: most are hidden by their siblings' neighbours or not) that
    /// translate and turn, as grains do.
    #[test]
    fn rigid_clusters_repair_to_the_build(seed in 1u64..u64::MAX, n in 5usize..40) {
        let mut rng = Rng(seed);
        let body: Vec<DVec3> = (0..4).map(|k| DVec3::new(0.03 * k as f64 - 0.045, 0.0, 0.0)).collect();
        let centres: Vec<DVec3> = (0..n).map(|_| rng.centred()).collect();
        let turns: Vec<DQuat> = (0..n)
            .map(|_| DQuat::from_scaled_axis(rng.centred() * 6.0))
            .collect();
        let place = |c: &[DVec3], q: &[DQuat]| -> Vec<WeightedPoint> {
            let mut out = Vec::new();
            for (x, r) in c.iter().zip(q) {
                for b in &body {
                    out.push(wp(*x + *r * *b, 0.04 * 0.04));
                }
            }
            enclosed(out, DVec3::ZERO, 1.0)
        };
        let velocity: Vec<DVec3> = (0..n).map(|_| rng.centred() * 0.004).collect();
        let spin: Vec<DVec3> = (0..n).map(|_| rng.centred() * 0.05).collect();
        let (mut c, mut q) = (centres, turns);
        let counters = follow(place(&c, &q), 40, |_, p| {
            for k in 0..n {
                c[k] += velocity[k];
                q[k] = DQuat::from_scaled_axis(spin[k]) * q[k];
            }
            p.copy_from_slice(&place(&c, &q));
        });
        prop_assert!(counters.rebuilds <= 4, "{} rebuilds in 40 steps", counters.rebuilds);
    }

    /// A tenth of the points jump by up to a tenth of their spacing at a
    /// time (as a skin places grains) while the rest stay exactly where
    /// they are, on a lattice jittered by 1e-9 (nearly cospherical fives
    /// everywhere, slack near zero) or at random, with budgets and
    /// without (as a skin repairs): points that stay are not re-tested,
    /// whatever their budgets, and every repair is the build.
    #[test]
    fn few_points_jump_while_the_rest_stay(
        seed in 1u64..u64::MAX,
        side in 3usize..6,
        lattice in any::<bool>(),
        budgets in any::<bool>(),
    ) {
        let mut rng = Rng(seed);
        let spacing = 1.0 / side as f64;
        let mut points = Vec::new();
        for i in 0..side {
            for j in 0..side {
                for k in 0..side {
                    let at = if lattice {
                        (DVec3::new(i as f64, j as f64, k as f64) + 0.5) * spacing
                            - 0.5
                            + rng.centred() * 1e-9
                    } else {
                        rng.centred()
                    };
                    points.push(wp(at, 0.04 * spacing * spacing));
                }
            }
        }
        let mut jumps = 0;
        let c = follow_with(enclosed(points, DVec3::ZERO, 1.0), 30, budgets, |_, p| {
            for q in &mut p[4..] {
                if rng.unit() < 0.1 {
                    q.point += rng.centred() * 0.1 * spacing;
                    jumps += 1;
                }
            }
        });
        // Only points that jumped leave their budgets. Slivers of the
        // lattice thinner than 2⁻¹⁶ of a jump turn over however far the
        // move is halved: the jumping points are taken out and inserted
        // again, with no build. A repair whose flips got stuck (facets no
        // flip fits, none flipping any more) builds afresh, counted: on the
        // jittered lattice, one case in about 1400 had one such repair in
        // its thirty.
        prop_assert!(c.violations <= jumps, "{} violations, {jumps} jumps", c.violations);
        prop_assert!(c.rebuilds == c.stuck && c.stuck <= 1, "{c:?}");
    }

    /// Weights that grow and shrink: points are hidden (4-1 flips) and
    /// uncovered (insertion again), over weights of fourteen decades.
    #[test]
    fn changing_weights_hide_and_uncover(seed in 1u64..u64::MAX, n in 20usize..100) {
        let mut rng = Rng(seed);
        let base: Vec<f64> = (0..n).map(|_| 10f64.powf(-12.0 + 14.0 * rng.unit())).collect();
        let points: Vec<_> = (0..n).map(|k| wp(rng.centred(), base[k].min(1e-2))).collect();
        let points = enclosed(points, DVec3::ZERO, 1.0);
        let phase: Vec<f64> = (0..n).map(|_| rng.unit() * 6.3).collect();
        let c = follow(points, 30, |s, p| {
            for k in 0..n {
                p[k + 4].weight = 0.01 * (1.0 + (phase[k] + 0.3 * s as f64).sin());
            }
        });
        prop_assert!(c.flips() > 0);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// The certificates' slack against the exact predicates: moving every
    /// point by less than the slack, in random directions and straight
    /// towards making the determinant vanish, never changes a sign. Near-
    /// degenerate inputs (a fifth point close to the orthosphere, a fourth
    /// close to the plane) give small slacks, far offsets scale-tests them.
    #[test]
    fn slack_is_never_too_generous(
        seed in 1u64..u64::MAX,
        squash in 0.0f64..1.0,
        offset in prop_oneof![Just(0.0), Just(1e4)],
        scale in prop_oneof![Just(1.0), Just(1e-3), Just(1e3)],
    ) {
        let mut rng = Rng(seed);
        let base = DVec3::splat(offset);
        let mut p: Vec<DVec3> = (0..5).map(|_| base + rng.centred() * scale).collect();
        // Squash the fourth point towards the plane of the first three.
        let n = (p[1] - p[0]).cross(p[2] - p[0]).normalize();
        let lift = n * n.dot(p[3] - p[0]) * squash;
        p[3] -= lift;
        let w: Vec<f64> = (0..5).map(|_| 0.05 * scale * scale * rng.unit()).collect();
        if orient3d(p[0], p[1], p[2], p[3]) <= 0 {
            p.swap(0, 1);
        }
        let o = orient3d(p[0], p[1], p[2], p[3]);
        let orient = orient_slack(p[0], p[1], p[2], p[3]);
        let ranked = |q: &[DVec3]| -> ([(WeightedPoint, u64); 4], (WeightedPoint, u64)) {
            let r = |k: usize| (wp(q[k], w[k]), k as u64);
            ([r(0), r(1), r(2), r(3)], r(4))
        };
        let (tet, t) = ranked(&p);
        let power = power_slack(tet.map(|x| x.0), t.0);
        let sign = power_test(tet, t);
        // Straight down the gradient: each point moved by 0.999 slack along
        // the direction that shrinks |D| fastest (finite differences).
        let steepest = |f: &dyn Fn(&[DVec3]) -> f64, slack: f64| -> Vec<DVec3> {
            let d0 = f(&p);
            let h = 1e-7 * scale;
            let mut q = p.clone();
            for k in 0..p.len() {
                let mut g = DVec3::ZERO;
                for a in 0..3 {
                    let mut r = p.clone();
                    r[k][a] += h;
                    g[a] = (f(&r) - d0) / h;
                }
                q[k] = p[k] - g.normalize_or_zero() * d0.signum() * 0.999 * slack;
            }
            q
        };
        let det3 = |q: &[DVec3]| (q[1] - q[0]).cross(q[2] - q[0]).dot(q[3] - q[0]);
        let q = steepest(&det3, orient);
        prop_assert_eq!(orient3d(q[0], q[1], q[2], q[3]), o, "steepest orientation");
        let lifted = |q: &[DVec3]| {
            let row = |k: usize| {
                let d = q[k] - q[4];
                [d.x, d.y, d.z, d.length_squared() - (w[k] - w[4])]
            };
            let m = [row(0), row(1), row(2), row(3)];
            let minor = |r: [usize; 3]| {
                let v = |i: usize| DVec3::new(m[i][0], m[i][1], m[i][2]);
                v(r[0]).cross(v(r[1])).dot(v(r[2]))
            };
            -m[0][3] * minor([1, 2, 3]) + m[1][3] * minor([0, 2, 3]) - m[2][3] * minor([0, 1, 3])
                + m[3][3] * minor([0, 1, 2])
        };
        let both = power.min(orient);
        if both > 0.0 {
            let q = steepest(&lifted, both);
            let (tet, t) = ranked(&q);
            prop_assert_eq!(power_test(tet, t), sign, "steepest power");
        }
        for _ in 0..40 {
            let q: Vec<DVec3> = p
                .iter()
                .map(|x| *x + rng.centred().normalize_or_zero() * 0.999 * rng.unit().sqrt() * orient)
                .collect();
            prop_assert_eq!(orient3d(q[0], q[1], q[2], q[3]), o, "orientation slack {}", orient);
            // The power test's sign means regularity only on a positive
            // tetrahedron: a repair holds both certificates.
            let both = power.min(orient);
            let q: Vec<DVec3> = p
                .iter()
                .map(|x| *x + rng.centred().normalize_or_zero() * 0.999 * both)
                .collect();
            if both > 0.0 {
                let (tet, t) = ranked(&q);
                prop_assert_eq!(power_test(tet, t), sign, "power slack {}", power);
            }
        }
    }
}

/// `n` random light points in the unit box inside [`enclosed`]'s hull, and
/// a random velocity for each (the hull's too, which callers skip).
fn drifting(seed: u64, n: usize) -> (Vec<WeightedPoint>, Vec<DVec3>) {
    let mut rng = Rng(seed);
    let points: Vec<_> = (0..n)
        .map(|_| wp(rng.centred(), 0.001 * rng.unit()))
        .collect();
    let points = enclosed(points, DVec3::ZERO, 1.0);
    let velocity = (0..n + 4).map(|_| rng.centred()).collect();
    (points, velocity)
}

/// Motion at every scale: steps far below the certificates' slack stand
/// without a test, larger ones are repaired; after every step the
/// triangulation is the build's.
#[test]
fn certified_steps_match_the_build() {
    let (points, velocity) = drifting(5, 300);
    let scales = [1e-9, 1e-7, 1e-5, 1e-3];
    let mut t = Regular::build(&points).unwrap();
    let mut points = points;
    // Facets tested per step at each scale (after its first step, which
    // renews the budgets the larger motion before it used up).
    let mut tested = [0u64; 4];
    for s in 0..200 {
        let phase = (s / 10) % 4;
        for (q, v) in points.iter_mut().zip(&velocity).skip(4) {
            q.point += *v * scales[phase];
        }
        let before = t.repair_counters().facets_tested;
        let _ = t.move_to(&points).unwrap();
        if s % 10 != 0 {
            tested[phase] += t.repair_counters().facets_tested - before;
        }
        assert_eq!(
            canonical(&t),
            canonical(&Regular::build(&points).unwrap()),
            "step {s}"
        );
    }
    let c = t.repair_counters();
    println!("{c:?}; facets tested at each scale {tested:?}");
    let facets = 2 * t.tets().count() as u64;
    // At 1e-9 of the box per step, far fewer than all facets per step.
    assert!(tested[0] < 45 * facets / 20, "{tested:?} of {facets}");
    assert!(tested[0] < tested[3], "{tested:?}");
    assert!(c.flips() > 0, "{c:?}");
}

/// Budgets switched on and off between repairs (as the triangulation broad
/// phase does without a skin): every repair is still the build's, and
/// [`Regular::budget_use`] tells small motion, which stays within its
/// budgets, from large motion, which leaves them.
#[test]
fn budgets_switched_between_repairs_match_the_build() {
    let (mut points, velocity) = drifting(9, 200);
    let mut t = Regular::build(&points).unwrap();
    // (had a budget, stayed within it) summed over each scale's steps
    // after its first two (the first renews budgets, the second is the
    // first the budgets it set can pass).
    let mut uses = [(0u64, 0u64); 2];
    for s in 0..120 {
        let large = (s / 20) % 2 == 1;
        let scale = if large { 3e-2 } else { 1e-8 };
        for (q, v) in points.iter_mut().zip(&velocity).skip(4) {
            q.point += *v * scale;
        }
        // On for runs of steps, off for others, switched mid-run too.
        t.keep_budgets(s % 7 != 3 && s % 11 != 5);
        let _ = t.move_to(&points).unwrap();
        assert_eq!(
            canonical(&t),
            canonical(&Regular::build(&points).unwrap()),
            "step {s}"
        );
        if t.keeps_budgets() && s % 20 >= 2 {
            let (had, kept) = t.budget_use();
            let u = &mut uses[usize::from(large)];
            *u = (u.0 + had, u.1 + kept);
        }
    }
    assert_regular(&t);
    let [small, large] = uses;
    println!("small motion {small:?}, large motion {large:?}");
    assert!(small.0 > 0 && 10 * small.1 > 9 * small.0, "{small:?}");
    assert!(large.0 > 0 && 2 * large.1 < large.0, "{large:?}");
}

/// A simple-cubic lattice (every eight neighbours cospherical) set moving:
/// the first steps leave exact degeneracy.
#[test]
fn lattice_leaves_degeneracy() {
    let mut rng = Rng(7);
    let mut points = Vec::new();
    for i in 0..6 {
        for j in 0..6 {
            for k in 0..6 {
                points.push(wp(DVec3::new(i as f64, j as f64, k as f64), 0.25));
            }
        }
    }
    let points = enclosed(points, DVec3::splat(2.5), 5.0);
    let velocity: Vec<DVec3> = (0..points.len()).map(|_| rng.centred() * 0.01).collect();
    let c = follow(points, 20, |_, p| {
        for (q, v) in p.iter_mut().zip(&velocity).skip(4) {
            q.point += *v;
        }
    });
    println!(
        "lattice: {} rebuilds, {} flips over 20 steps",
        c.rebuilds,
        c.flips()
    );
    assert!(c.flips() > 0);
}

/// Points added one at a time after a build give the build of all.
#[test]
fn additions_give_the_build_of_all() {
    let mut rng = Rng(11);
    let points: Vec<_> = (0..400)
        .map(|_| wp(rng.centred(), 0.003 * rng.unit()))
        .collect();
    let mut t = Regular::build(&points[..50]).unwrap();
    for p in &points[50..] {
        let _ = t.add(*p).unwrap();
    }
    assert_eq!(canonical(&t), canonical(&Regular::build(&points).unwrap()));
    // Added beyond the hull too.
    let mut t = Regular::build(&points[..50]).unwrap();
    let wide: Vec<_> = (0..50).map(|_| wp(rng.centred() * 8.0, 0.01)).collect();
    for p in &wide {
        let _ = t.add(*p).unwrap();
    }
    let all: Vec<_> = points[..50].iter().chain(&wide).copied().collect();
    assert_eq!(canonical(&t), canonical(&Regular::build(&all).unwrap()));
}

/// A heavy point added among many light ones hides a ball of them: one
/// cavity of well over a thousand facets (past the edge table an insertion
/// keeps), and the result is still the build of all.
#[test]
fn a_heavy_addition_hides_a_crowd() {
    let mut rng = Rng(5);
    let mut points: Vec<_> = (0..5000)
        .map(|_| wp(rng.centred(), 1e-6 * rng.unit()))
        .collect();
    let mut t = Regular::build(&points).unwrap();
    let before = t.counters().created;
    let heavy = wp(DVec3::new(0.01, -0.02, 0.015), 0.45 * 0.45);
    let i = t.add(heavy).unwrap();
    points.push(heavy);
    let made = t.counters().created - before;
    assert!(made > 1100, "{made} tetrahedra made");
    let hidden = (0..points.len()).filter(|&k| t.is_hidden(k)).count();
    assert!(!t.is_hidden(i as usize) && hidden > 1000, "{hidden} hidden");
    assert_eq!(canonical(&t), canonical(&Regular::build(&points).unwrap()));
    // Light points added after it, inside its ball and outside.
    for _ in 0..200 {
        let p = wp(rng.centred(), 1e-6 * rng.unit());
        let _ = t.add(p).unwrap();
        points.push(p);
    }
    assert_eq!(canonical(&t), canonical(&Regular::build(&points).unwrap()));
}

/// Removing points (vertices and hidden ones, interior and on the hull)
/// gives the build of the rest; points they hid come back.
#[test]
fn removals_give_the_build_of_the_rest() {
    for seed in 1..6u64 {
        let mut rng = Rng(seed);
        let n = 300;
        let points: Vec<_> = (0..n)
            .map(|_| wp(rng.centred(), 0.02 * rng.unit().powi(3)))
            .collect();
        let mut t = Regular::build(&points).unwrap();
        let mut gone = vec![false; n];
        for _ in 0..150 {
            let i = (rng.unit() * n as f64) as usize;
            t.remove(i as u32).unwrap();
            gone[i] = true;
        }
        let kept: Vec<u32> = (0..n as u32).filter(|&i| !gone[i as usize]).collect();
        let rest: Vec<_> = kept.iter().map(|&i| points[i as usize]).collect();
        let fresh = Regular::build(&rest).unwrap();
        let (tets, hidden) = canonical(&fresh);
        let global = |x: u32| {
            if x == INFINITE {
                INFINITE
            } else {
                kept[x as usize]
            }
        };
        let mut mapped: Vec<[u32; 4]> = tets
            .iter()
            .map(|v| {
                let mut w = v.map(global);
                w.sort_unstable();
                w
            })
            .collect();
        mapped.sort_unstable();
        let (mine, my_hidden) = canonical(&t);
        assert_eq!(mine, mapped, "seed {seed}");
        for (k, &i) in kept.iter().enumerate() {
            assert_eq!(my_hidden[i as usize], hidden[k], "seed {seed} point {i}");
        }
        for (i, &g) in gone.iter().enumerate() {
            assert_eq!(t.is_removed(i), g);
        }
        assert_regular(&t);
        println!("seed {seed}: {:?}", t.repair_counters());
    }
}
