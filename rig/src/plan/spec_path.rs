//! Numeric fields of a scenario by their spec path, as a search varies them:
//! `scenarios[0].disturbance.segments[0].duration_s`, `scenarios[1].faults[0].fault.bias`. The
//! path names a number that is already in the spec (so a typo is refused, not silently added),
//! in the campaign's own scenario numbering; a run's spec holds only its scenario, as index 0.

use crate::error::SpecError;
use crate::spec::CampaignSpec;
use serde_json::Value;

/// Whether `name` is a spec path rather than a sweep axis.
pub fn is_path(name: &str) -> bool {
    name.starts_with("scenarios[")
}

/// One step of a path: a key or an index.
enum Step<'a> {
    Key(&'a str),
    Index(usize),
}

fn steps(path: &str) -> Result<Vec<Step<'_>>, String> {
    let mut out = Vec::new();
    for part in path.split('.') {
        let (key, mut rest) = part.split_once('[').map_or((part, ""), |(k, r)| (k, r));
        if key.is_empty() && out.is_empty() {
            return Err("starts with an index".into());
        }
        if !key.is_empty() {
            out.push(Step::Key(key));
        }
        while !rest.is_empty() {
            let (index, after) = rest
                .split_once(']')
                .ok_or_else(|| format!("`{part}` has an unclosed `[`"))?;
            let index: usize = index
                .parse()
                .map_err(|_| format!("`[{index}]` is not an index"))?;
            out.push(Step::Index(index));
            rest = after.strip_prefix('[').unwrap_or(after);
            if !after.is_empty() && !after.starts_with('[') {
                return Err(format!("`{part}` has text after `]`"));
            }
        }
    }
    Ok(out)
}

/// `spec` (one run's: its scenario at index 0, which is `scenario` of the campaign) with the
/// number at each `path` set to its value. Each refusal names the path.
pub fn set_all(
    spec: CampaignSpec,
    scenario: usize,
    values: &[(&str, f64)],
) -> Result<CampaignSpec, SpecError> {
    if values.is_empty() {
        return Ok(spec);
    }
    let mut doc = serde_json::to_value(&spec).map_err(|e| SpecError::new("spec", e.to_string()))?;
    for (path, v) in values {
        let bad = |reason: String| SpecError::new(*path, reason);
        if !v.is_finite() {
            return Err(bad(format!("must be a finite number, got {v}")));
        }
        let steps = steps(path).map_err(bad)?;
        match steps.get(..2) {
            Some([Step::Key("scenarios"), Step::Index(i)]) if *i == scenario => {}
            Some([Step::Key("scenarios"), Step::Index(i)]) => {
                return Err(bad(format!(
                    "names scenario {i}, but this run is of scenario {scenario}"
                )));
            }
            _ => return Err(bad("a path starts `scenarios[i].`".into())),
        }
        let mut at = &mut doc["scenarios"][0];
        for step in &steps[2..] {
            at = match step {
                Step::Key(k) => at.get_mut(*k),
                Step::Index(i) => at.get_mut(*i),
            }
            .ok_or_else(|| {
                bad("is not in the spec (a path names a number that is there)".into())
            })?;
        }
        if !at.is_number() {
            return Err(bad(format!("is not a number in the spec ({at})")));
        }
        *at = Value::from(*v);
    }
    serde_json::from_value(doc).map_err(|e| SpecError::new(values[0].0, e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> CampaignSpec {
        crate::presets::preset("paper-b").unwrap()
    }

    #[test]
    fn a_path_sets_the_number_it_names_and_nothing_else() {
        let base = spec();
        let single = crate::plan::Plan::build(base, &crate::plan::Limits::default())
            .unwrap()
            .runs[1]
            .spec()
            .clone();
        let path = "scenarios[1].disturbance.segments[0].duration_s";
        let out = set_all(single.clone(), 1, &[(path, 0.75)]).unwrap();
        let before = serde_json::to_value(&single).unwrap();
        let mut after = serde_json::to_value(&out).unwrap();
        assert_eq!(
            after["scenarios"][0]["disturbance"]["segments"][0]["duration_s"],
            0.75
        );
        after["scenarios"][0]["disturbance"]["segments"][0]["duration_s"] =
            before["scenarios"][0]["disturbance"]["segments"][0]["duration_s"].clone();
        assert_eq!(after, before);
    }

    #[test]
    fn a_bad_path_is_refused_naming_it() {
        let single = crate::plan::Plan::build(spec(), &crate::plan::Limits::default())
            .unwrap()
            .runs[0]
            .spec()
            .clone();
        for path in [
            "scenarios[0].disturbance.segments[9].duration_s",
            "scenarios[0].no_such_field",
            "scenarios[0].name",
            "scenarios[3].duration_s",
            "scenarios[x].duration_s",
        ] {
            let e = set_all(single.clone(), 0, &[(path, 1.0)]).unwrap_err();
            assert_eq!(e.field, path, "{e:?}");
        }
    }
}
