//! Independent oracles shared by the whole-engine tests. Nothing here calls
//! the code under test.
#![allow(dead_code, clippy::needless_range_loop)]

use std::io::Write;
use std::sync::{Arc, Mutex};

use glam::DVec3;

/// An output the test reads back while the run writes it (trace rows,
/// contact rows): a shared buffer.
#[derive(Clone, Default)]
pub struct Shared(pub Arc<Mutex<Vec<u8>>>);

impl Write for Shared {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// `f` run on a pool of `threads` threads.
pub fn on_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

/// The bits of every coordinate, for comparisons to the bit.
pub fn bits(v: &[DVec3]) -> Vec<u64> {
    v.iter()
        .flat_map(|x| x.to_array())
        .map(f64::to_bits)
        .collect()
}

/// Solve the m×m system g x = rhs by Gauss–Jordan with partial pivoting;
/// `None` when singular.
pub fn solve(g: &[[f64; 6]; 6], rhs: &[f64; 6], m: usize) -> Option<[f64; 6]> {
    let mut a = *g;
    let mut b = *rhs;
    let scale = (0..m).map(|i| a[i][i].abs()).fold(0.0, f64::max);
    for c in 0..m {
        let piv = (c..m).max_by(|x, y| a[*x][c].abs().total_cmp(&a[*y][c].abs()))?;
        if a[piv][c].abs() <= 1e-13 * scale {
            return None;
        }
        a.swap(c, piv);
        b.swap(c, piv);
        for row in 0..m {
            if row != c {
                let f = a[row][c] / a[c][c];
                for k in 0..m {
                    a[row][k] -= f * a[c][k];
                }
                b[row] -= f * b[c];
            }
        }
    }
    let mut x = [0.0; 6];
    for i in 0..m {
        x[i] = b[i] / a[i][i];
    }
    Some(x)
}

fn subsets(n: usize) -> Vec<Vec<usize>> {
    (1u32..(1 << n))
        .map(|mask| (0..n).filter(|k| mask & (1 << k) != 0).collect())
        .collect()
}

/// Distance of two simplices by the optimality conditions: over every pair of
/// faces, the minimiser on their affine hulls, kept when it lies inside both
/// faces. Exact up to rounding, and a different method from the code under
/// test (no feature case analysis, no clamping).
pub fn simplex_distance(a: &[DVec3], b: &[DVec3]) -> f64 {
    let mut best = f64::INFINITY;
    for ia in subsets(a.len()) {
        for ib in subsets(b.len()) {
            let oa = a[ia[0]];
            let ob = b[ib[0]];
            let mut dirs: Vec<DVec3> = ia[1..].iter().map(|&k| a[k] - oa).collect();
            dirs.extend(ib[1..].iter().map(|&k| ob - b[k]));
            let na = ia.len() - 1;
            let m = dirs.len();
            // x − y = (oa − ob) + Σ z_i dirs_i; minimise |x − y|².
            let mut g = [[0.0; 6]; 6];
            let mut rhs = [0.0; 6];
            for i in 0..m {
                for j in 0..m {
                    g[i][j] = dirs[i].dot(dirs[j]);
                }
                rhs[i] = -dirs[i].dot(oa - ob);
            }
            let z = if m == 0 {
                Some([0.0; 6])
            } else {
                solve(&g, &rhs, m)
            };
            let Some(z) = z else { continue };
            let inside = |s: &[f64]| s.iter().all(|x| *x >= 0.0) && s.iter().sum::<f64>() <= 1.0;
            if inside(&z[..na]) && inside(&z[na..m]) {
                let diff = (oa - ob) + (0..m).map(|i| dirs[i] * z[i]).sum::<DVec3>();
                best = best.min(diff.length());
            }
        }
    }
    best
}

/// Distance from a point to a simplex (same method).
pub fn distance_to_simplex(p: DVec3, v: &[DVec3]) -> f64 {
    simplex_distance(&[p], v)
}

/// Points of a simplex on a barycentric grid with `k` steps per edge.
pub fn sample_simplex(v: &[DVec3], k: usize) -> Vec<DVec3> {
    let mut out = Vec::new();
    let mut idx = vec![0usize; v.len()];
    fn rec(
        level: usize,
        left: usize,
        idx: &mut Vec<usize>,
        v: &[DVec3],
        k: usize,
        out: &mut Vec<DVec3>,
    ) {
        if level == v.len() - 1 {
            idx[level] = left;
            let p = (0..v.len())
                .map(|i| v[i] * (idx[i] as f64 / k as f64))
                .sum();
            out.push(p);
            return;
        }
        for c in 0..=left {
            idx[level] = c;
            rec(level + 1, left - c, idx, v, k, out);
        }
    }
    rec(0, k, &mut idx, v, k, &mut out);
    out
}

/// The error function by its Taylor series (|x| ≤ 4: better than 1e-10).
#[allow(dead_code)]
pub fn erf(x: f64) -> f64 {
    let (mut term, mut sum) = (x, x);
    for n in 1..200 {
        term *= -x * x / n as f64;
        sum += term / (2 * n + 1) as f64;
    }
    sum * 2.0 / std::f64::consts::PI.sqrt()
}
