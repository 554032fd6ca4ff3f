//! The search's methods, its shrink and its envelope. Each asks its [`Evaluate`] for batches of
//! points (as many as there are workers, so a batch keeps every core busy) and reads back their
//! robustness; everything is seeded, so the same spec gives the same points, in the same order.

use super::{Baseline, Boundary, Evaluate, Evaluated, Method, Point, SearchReport, SearchSpec};
use wiprig_plant_emulator::rng::{NoiseRng, stream};

/// What has been evaluated so far.
struct Tally<'a> {
    eval: &'a mut dyn Evaluate,
    evaluations: u32,
}

impl Tally<'_> {
    fn run(&mut self, points: Vec<Point>) -> Result<Vec<Evaluated>, String> {
        if points.is_empty() {
            return Ok(Vec::new());
        }
        if self.evaluations as usize + points.len() > super::MAX_EVALUATIONS as usize {
            return Err(format!(
                "the search would take more than {} runs",
                super::MAX_EVALUATIONS
            ));
        }
        let got = self.eval.evaluate(&points)?;
        if got.len() != points.len() {
            return Err(format!(
                "{} points gave {} results",
                points.len(),
                got.len()
            ));
        }
        self.evaluations += points.len() as u32;
        Ok(points
            .into_iter()
            .zip(got)
            .map(|(point, (robustness, run))| Evaluated {
                point: point.into_iter().collect(),
                robustness,
                run,
            })
            .collect())
    }
}

fn worse(a: &Evaluated, b: &Evaluated) -> bool {
    a.robustness < b.robustness
}

/// Whether `lo` and `hi` are within `tolerance` of each other, relative to their size.
fn close(lo: f64, hi: f64, tolerance: f64) -> bool {
    (hi - lo).abs() <= tolerance * lo.abs().max(hi.abs()).max(1e-12)
}

/// What one method's search of the box found.
struct Found {
    worst: Option<Evaluated>,
    /// `[evaluation, best so far]` after each batch, counted from this search's start.
    history: Vec<(u32, f64)>,
    /// The evaluation (from 1) that first falsified, if one did.
    first_falsified_at: Option<u32>,
}

/// Carries out `search` (validated against its campaign) in batches of `batch` points: its
/// method over the box, then its shrink, its envelope and its baseline.
pub fn run(
    search: &SearchSpec,
    batch: usize,
    eval: &mut dyn Evaluate,
) -> Result<SearchReport, String> {
    let batch = batch.max(1);
    let mut tally = Tally {
        eval,
        evaluations: 0,
    };
    let found = search_box(search, search.method, batch, &mut tally)?;
    let falsified = found.worst.as_ref().is_some_and(|w| w.robustness < 0.0);
    let minimal = match (&search.shrink, &found.worst) {
        (Some(axis), Some(w)) if falsified => Some(shrink(search, axis, w, &mut tally)?),
        _ => None,
    };
    let envelope = match &search.envelope {
        Some(env) => envelope(search, env, batch, &mut tally)?,
        None => Vec::new(),
    };
    let baseline = match search.baseline {
        Some(method) => {
            let b = search_box(search, method, batch, &mut tally)?;
            Some(Baseline {
                method,
                falsified: b.worst.as_ref().is_some_and(|w| w.robustness < 0.0),
                first_falsified_at: b.first_falsified_at,
                worst: b.worst,
                history: b.history,
            })
        }
        None => None,
    };
    Ok(SearchReport {
        method: search.method,
        evaluations: tally.evaluations,
        falsified,
        first_falsified_at: found.first_falsified_at,
        worst: found.worst,
        minimal,
        envelope,
        history: found.history,
        baseline,
    })
}

/// `method` over the box, to the budget (bisect: until its bracket is within the tolerance).
fn search_box(
    search: &SearchSpec,
    method: Method,
    batch: usize,
    tally: &mut Tally,
) -> Result<Found, String> {
    let start = tally.evaluations;
    let mut found = Found {
        worst: None,
        history: Vec::new(),
        first_falsified_at: None,
    };
    let note = |done: &[Evaluated], tally: &Tally, found: &mut Found| {
        let before = tally.evaluations - start - done.len() as u32;
        for (i, e) in done.iter().enumerate() {
            if e.robustness < 0.0 && found.first_falsified_at.is_none() {
                found.first_falsified_at = Some(before + i as u32 + 1);
            }
            if found.worst.as_ref().is_none_or(|w| worse(e, w)) {
                found.worst = Some(e.clone());
            }
        }
        if let Some(w) = &found.worst {
            found
                .history
                .push((tally.evaluations - start, w.robustness));
        }
    };
    let used = |tally: &Tally| tally.evaluations - start;
    match method {
        Method::Random | Method::Lhs => {
            let points = if method == Method::Random {
                random_points(search)
            } else {
                lhs_points(search)
            };
            for chunk in points.chunks(batch) {
                let done = tally.run(chunk.to_vec())?;
                note(&done, tally, &mut found);
            }
        }
        Method::Cmaes => {
            let names: Vec<&String> = search.vary.keys().collect();
            let ranges: Vec<[f64; 2]> = search.vary.values().copied().collect();
            let rng = NoiseRng::new(search.seed, stream::OTHER + 5);
            let mut es = super::cmaes::Cmaes::new(names.len(), rng);
            while used(tally) < search.budget {
                let left = (search.budget - used(tally)) as usize;
                let mut unit = es.ask();
                unit.truncate(left);
                let points: Vec<Point> = unit
                    .iter()
                    .map(|u| {
                        (names.iter().zip(&ranges).zip(u))
                            .map(|((n, [lo, hi]), u)| ((*n).clone(), lo + (hi - lo) * u))
                            .collect()
                    })
                    .collect();
                let done = tally.run(points)?;
                let values: Vec<f64> = done.iter().map(|e| e.robustness).collect();
                note(&done, tally, &mut found);
                if values.len() < es.lambda() {
                    break;
                }
                es.tell(&values);
            }
        }
        Method::Bisect => {
            let (name, [lo, hi]) = search.vary.iter().next().ok_or("bisect needs an axis")?;
            let at = |v: f64| vec![(name.clone(), v)];
            let ends = tally.run(vec![at(*lo), at(*hi)])?;
            note(&ends, tally, &mut found);
            let (mut a, mut b) = (ends[0].clone(), ends[1].clone());
            // Only a change of verdict between the ends has a boundary to close in on.
            while (a.robustness > 0.0) != (b.robustness > 0.0)
                && used(tally) < search.budget
                && !close(a.point[name], b.point[name], search.tolerance)
            {
                let mid = 0.5 * (a.point[name] + b.point[name]);
                let m = tally.run(vec![at(mid)])?.remove(0);
                note(std::slice::from_ref(&m), tally, &mut found);
                if (m.robustness > 0.0) == (a.robustness > 0.0) {
                    a = m;
                } else {
                    b = m;
                }
            }
        }
    }
    Ok(found)
}

/// `budget` uniform points in the box.
fn random_points(search: &SearchSpec) -> Vec<Point> {
    let mut rng = NoiseRng::new(search.seed, stream::OTHER + 3);
    (0..search.budget)
        .map(|_| {
            (search.vary.iter())
                .map(|(name, [lo, hi])| (name.clone(), lo + (hi - lo) * rng.uniform()))
                .collect()
        })
        .collect()
}

/// A Latin hypercube of `budget` points: each axis in `budget` equal strata, each stratum
/// used once, the strata of the axes paired at random.
fn lhs_points(search: &SearchSpec) -> Vec<Point> {
    let n = search.budget as usize;
    let mut rng = NoiseRng::new(search.seed, stream::OTHER + 4);
    let columns: Vec<Vec<f64>> = (search.vary.values())
        .map(|[lo, hi]| {
            let mut strata: Vec<usize> = (0..n).collect();
            // Fisher-Yates.
            for i in (1..n).rev() {
                let j = ((rng.uniform() * (i + 1) as f64) as usize).min(i);
                strata.swap(i, j);
            }
            strata
                .into_iter()
                .map(|s| lo + (hi - lo) * (s as f64 + rng.uniform()) / n as f64)
                .collect()
        })
        .collect();
    (0..n)
        .map(|i| {
            (search.vary.keys())
                .zip(&columns)
                .map(|(name, col)| (name.clone(), col[i]))
                .collect()
        })
        .collect()
}

/// From the falsifying point `from`, the smallest value of `axis` that still fails, to the
/// tolerance: the low end of its range if that fails already, else a bisection between the low
/// end (which holds) and `from`'s value.
fn shrink(
    search: &SearchSpec,
    axis: &str,
    from: &Evaluated,
    tally: &mut Tally,
) -> Result<Evaluated, String> {
    let [lo, _] = search.vary[axis];
    let with = |v: f64| -> Point {
        (from.point.iter())
            .map(|(n, x)| (n.clone(), if n == axis { v } else { *x }))
            .collect()
    };
    let low = tally.run(vec![with(lo)])?.remove(0);
    if low.robustness < 0.0 {
        return Ok(low);
    }
    let (mut holds, mut fails) = (lo, from.clone());
    while !close(holds, fails.point[axis], search.tolerance) {
        let mid = 0.5 * (holds + fails.point[axis]);
        let m = tally.run(vec![with(mid)])?.remove(0);
        if m.robustness < 0.0 {
            fails = m;
        } else {
            holds = mid;
        }
    }
    Ok(fails)
}

/// For each x value, the boundary in y: bracketed on a coarse grid over y's range, then
/// bisected to the tolerance, every x value's bisection in the same batches.
fn envelope(
    search: &SearchSpec,
    env: &super::EnvelopeSpec,
    batch: usize,
    tally: &mut Tally,
) -> Result<Vec<Boundary>, String> {
    let Some((x_name, xs)) = env.x.iter().next() else {
        return Ok(Vec::new());
    };
    let [y_lo, y_hi] = search.vary[&env.y];
    let tolerance = env.tolerance.unwrap_or(search.tolerance);
    let g = env.grid as usize;
    let ys: Vec<f64> = (0..g)
        .map(|k| y_lo + (y_hi - y_lo) * k as f64 / (g - 1) as f64)
        .collect();
    let at = |x: f64, y: f64| vec![(x_name.clone(), x), (env.y.clone(), y)];
    let grid_points: Vec<Point> = xs
        .iter()
        .flat_map(|x| ys.iter().map(move |y| at(*x, *y)))
        .collect();
    let mut grid = Vec::new();
    for chunk in grid_points.chunks(batch) {
        grid.extend(tally.run(chunk.to_vec())?);
    }
    // Per x: the bracket (holds, fails) still open, and what the grid said.
    let mut out = Vec::new();
    let mut open: Vec<(usize, f64, f64)> = Vec::new();
    for (i, x) in xs.iter().enumerate() {
        let held: Vec<bool> = grid[i * g..(i + 1) * g]
            .iter()
            .map(|e| e.robustness > 0.0)
            .collect();
        let first_fail = held.iter().position(|h| !h);
        let monotone = first_fail.is_none_or(|k| held[k..].iter().all(|h| !h));
        out.push(Boundary {
            x: *x,
            boundary: None,
            monotone,
            fails_from_start: first_fail == Some(0),
        });
        if let Some(k) = first_fail.filter(|k| *k > 0) {
            open.push((i, ys[k - 1], ys[k]));
        }
    }
    while !open.is_empty() {
        let (done, going): (Vec<_>, Vec<_>) = open
            .into_iter()
            .partition(|(_, holds, fails)| close(*holds, *fails, tolerance));
        for (i, _, fails) in done {
            out[i].boundary = Some(fails);
        }
        open = Vec::new();
        for chunk in going.chunks(batch) {
            let points: Vec<Point> = chunk
                .iter()
                .map(|(i, h, f)| at(xs[*i], 0.5 * (h + f)))
                .collect();
            let got = tally.run(points)?;
            for ((i, h, f), e) in chunk.iter().zip(got) {
                let mid = 0.5 * (h + f);
                open.push(if e.robustness > 0.0 {
                    (*i, mid, *f)
                } else {
                    (*i, *h, mid)
                });
            }
        }
    }
    Ok(out)
}
