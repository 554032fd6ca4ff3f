//! The engine against evaluators whose boundary is known in closed form.

use super::*;

/// Robustness `1 - y / (3 + x)`: holds below `y = 3 + x`, fails above; `x` is the weight.
struct Linear {
    calls: usize,
}

impl Evaluate for Linear {
    fn evaluate(&mut self, points: &[Point]) -> Result<Vec<(f64, Option<i64>)>, String> {
        self.calls += 1;
        Ok(points
            .iter()
            .map(|p| {
                let get = |n: &str| p.iter().find(|(k, _)| k == n).map_or(0.0, |(_, v)| *v);
                (
                    1.0 - get("push_scale") / (3.0 + get("upper_weight_kg")),
                    None,
                )
            })
            .collect())
    }
}

fn spec(method: Method) -> SearchSpec {
    serde_json::from_value(serde_json::json!({
        "scenario": 0, "vary": {"push_scale": [0.5, 8.0]}, "method": method,
        "budget": 40, "seed": 3, "shrink": "push_scale", "tolerance": 0.001,
        "envelope": {"x": {"upper_weight_kg": [0.0, 2.0, 4.0]}, "y": "push_scale"}
    }))
    .unwrap()
}

#[test]
fn shrink_and_envelope_find_the_closed_form_boundary() {
    for method in [Method::Cmaes, Method::Random, Method::Lhs, Method::Bisect] {
        let report = run(&spec(method), 2, &mut Linear { calls: 0 }).unwrap();
        assert!(report.falsified, "{method:?}");
        let minimal = report.minimal.unwrap();
        let y = minimal.point["push_scale"];
        assert!(minimal.robustness < 0.0);
        assert!((y - 3.0).abs() <= 0.001 * 3.0 + 1e-9, "{method:?}: {y}");
        for (b, x) in report.envelope.iter().zip([0.0, 2.0, 4.0]) {
            let boundary = b.boundary.unwrap();
            assert!(b.monotone && !b.fails_from_start);
            assert!(
                boundary >= 3.0 + x && boundary <= (3.0 + x) * 1.001 + 1e-9,
                "{b:?}"
            );
        }
    }
}

#[test]
fn the_same_seed_gives_the_same_history_and_another_seed_another() {
    let a = run(&spec(Method::Random), 4, &mut Linear { calls: 0 }).unwrap();
    let b = run(&spec(Method::Random), 4, &mut Linear { calls: 0 }).unwrap();
    assert_eq!(a, b);
    let mut other = spec(Method::Random);
    other.seed = 4;
    let c = run(&other, 4, &mut Linear { calls: 0 }).unwrap();
    assert_ne!(a.history, c.history);
    // The best robustness so far only goes down, one batch at a time.
    assert!(
        a.history
            .windows(2)
            .all(|w| w[1].1 <= w[0].1 && w[1].0 > w[0].0)
    );
}

#[test]
fn a_latin_hypercube_uses_every_stratum_of_every_axis_once() {
    let mut s = spec(Method::Lhs);
    s.vary.insert("upper_weight_kg".into(), [0.0, 10.0]);
    let points = methods_lhs(&s);
    assert_eq!(points.len(), 40);
    for (name, [lo, hi]) in &s.vary {
        let mut strata: Vec<usize> = points
            .iter()
            .map(|p| {
                let v = p.iter().find(|(n, _)| n == name).unwrap().1;
                ((v - lo) / (hi - lo) * 40.0) as usize
            })
            .collect();
        strata.sort();
        assert_eq!(strata, (0..40).collect::<Vec<_>>(), "{name}");
    }
}

fn methods_lhs(s: &SearchSpec) -> Vec<Point> {
    // The points the method evaluates, recorded through an evaluator.
    struct Record(Vec<Point>);
    impl Evaluate for Record {
        fn evaluate(&mut self, points: &[Point]) -> Result<Vec<(f64, Option<i64>)>, String> {
            self.0.extend_from_slice(points);
            Ok(points.iter().map(|_| (1.0, None)).collect())
        }
    }
    let mut s = s.clone();
    s.shrink = None;
    s.envelope = None;
    let mut r = Record(Vec::new());
    run(&s, 7, &mut r).unwrap();
    r.0
}

#[test]
fn bisect_stops_at_the_tolerance_within_its_budget() {
    let mut s = spec(Method::Bisect);
    s.shrink = None;
    s.envelope = None;
    let report = run(&s, 1, &mut Linear { calls: 0 }).unwrap();
    assert!(report.evaluations <= 40);
    let worst = report.worst.unwrap();
    assert!(worst.robustness < 0.0);
}

#[test]
fn cmaes_falsifies_with_fewer_evaluations_than_random_search_on_a_narrow_failure() {
    // Fails only in a small corner of a 3-d box: robustness is the distance to it, less its
    // radius.
    struct Corner;
    impl Evaluate for Corner {
        fn evaluate(&mut self, points: &[Point]) -> Result<Vec<(f64, Option<i64>)>, String> {
            Ok(points
                .iter()
                .map(|p| {
                    let d: f64 = p.iter().map(|(_, v)| (v - 0.9).powi(2)).sum::<f64>().sqrt();
                    (d - 0.05, None)
                })
                .collect())
        }
    }
    let first_falsified = |method: Method, seed: u64| -> u32 {
        let s: SearchSpec = serde_json::from_value(serde_json::json!({
            "scenario": 0, "method": method, "budget": 2000, "seed": seed,
            "vary": {"a": [0.0, 1.0], "b": [0.0, 1.0], "c": [0.0, 1.0]}
        }))
        .unwrap();
        let report = run(&s, 1, &mut Corner).unwrap();
        report
            .history
            .iter()
            .find(|(_, r)| *r < 0.0)
            .map_or(u32::MAX, |(n, _)| *n)
    };
    let median = |method| {
        let mut n: Vec<u32> = (0..9).map(|seed| first_falsified(method, seed)).collect();
        n.sort();
        n[4]
    };
    let (es, random) = (median(Method::Cmaes), median(Method::Random));
    assert!(es < random, "cmaes {es} vs random {random}");
}

#[test]
fn the_baseline_searches_the_same_box_with_its_own_count_and_first_falsification() {
    let mut s = spec(Method::Cmaes);
    s.shrink = None;
    s.envelope = None;
    s.baseline = Some(Method::Random);
    let report = run(&s, 3, &mut Linear { calls: 0 }).unwrap();
    let baseline = report.baseline.clone().unwrap();
    // Same budget each, counted from each one's own start.
    assert_eq!(report.evaluations, 2 * s.budget);
    assert_eq!(report.history.last().unwrap().0, s.budget);
    assert_eq!(baseline.history.last().unwrap().0, s.budget);
    // The baseline is exactly a random search of its own.
    let mut alone = s.clone();
    alone.method = Method::Random;
    alone.baseline = None;
    let random = run(&alone, 3, &mut Linear { calls: 0 }).unwrap();
    assert_eq!(baseline.history, random.history);
    assert_eq!(baseline.worst, random.worst);
    assert_eq!(baseline.first_falsified_at, random.first_falsified_at);
    // The first falsification is the first point whose robustness is negative, counted from 1.
    let first = random.first_falsified_at.unwrap();
    let points = {
        struct Record(Vec<f64>);
        impl Evaluate for Record {
            fn evaluate(&mut self, p: &[Point]) -> Result<Vec<(f64, Option<i64>)>, String> {
                let got = Linear { calls: 0 }.evaluate(p)?;
                self.0.extend(got.iter().map(|(r, _)| *r));
                Ok(got)
            }
        }
        let mut r = Record(Vec::new());
        run(&alone, 3, &mut r).unwrap();
        r.0
    };
    assert!(points[first as usize - 1] < 0.0);
    assert!(points[..first as usize - 1].iter().all(|r| *r >= 0.0));
}
