//! CSV force profiles (`t_s,force_n`).

use super::*;

/// Parses a `t_s,force_n` profile: two comma-separated columns, `#` starts a comment, blank
/// lines are skipped, and the first line may be a header (both columns non-numeric; one bad
/// column is an error, not a header, so a typo is not silently dropped). Times must be
/// non-decreasing, and there are at most [`MAX_PROFILE_POINTS`] points (parsing stops at the
/// first one over, so a huge file is refused without being held as points). Errors carry the
/// 1-based line number.
pub fn parse_profile_csv(text: &str) -> Result<Vec<[f64; 2]>, DisturbanceError> {
    let line_err = |line: usize, message: String| DisturbanceError {
        line: Some(line),
        ..top_err(None, message)
    };
    let mut points: Vec<[f64; 2]> = Vec::new();
    let mut first = true;
    for (idx, raw) in text.lines().enumerate() {
        let line = idx + 1;
        let content = raw.split('#').next().unwrap_or("");
        let content = content.trim().trim_start_matches('\u{feff}');
        if content.is_empty() {
            continue;
        }
        let cols: Vec<&str> = content.split(',').map(str::trim).collect();
        if cols.len() != 2 {
            let msg = format!("expected 2 columns `t_s,force_n`, got {}", cols.len());
            return Err(line_err(line, msg));
        }
        let parsed = [cols[0].parse::<f64>(), cols[1].parse::<f64>()];
        if std::mem::take(&mut first) && parsed.iter().all(Result::is_err) {
            continue; // header
        }
        let mut p = [0.0; 2];
        for (c, r) in parsed.iter().enumerate() {
            match r {
                Ok(v) if v.is_finite() => p[c] = *v,
                _ => {
                    return Err(line_err(
                        line,
                        format!("bad number `{}` in column {}", cols[c], c + 1),
                    ));
                }
            }
        }
        if let Some(last) = points.last()
            && p[0] < last[0]
        {
            let msg = format!("time {} is before the previous time {}", p[0], last[0]);
            return Err(line_err(line, msg));
        }
        if points.len() == MAX_PROFILE_POINTS {
            let msg = format!("more than {MAX_PROFILE_POINTS} data points");
            return Err(line_err(line, msg));
        }
        points.push(p);
    }
    if points.is_empty() {
        return Err(top_err(None, "profile has no data points"));
    }
    Ok(points)
}
