//! Routing tags: `"requires": ["f2808", "lab-2"]` on a campaign or a scenario sends its runs
//! only to a rig that has every one of those tags (a rig agent's `--tags`). Tags are short
//! names, so a typo is refused at submission rather than left to wait for a rig that cannot
//! exist.

use super::{CampaignSpec, bad};
use crate::error::SpecError;

/// Most tags one list may hold.
pub const MAX_TAGS: usize = 16;
/// Longest tag (bytes).
pub const MAX_TAG_BYTES: usize = 64;

/// A tag is 1 to 64 of `A-Z a-z 0-9 _ . -`.
pub fn check_tag(tag: &str) -> Result<(), String> {
    if tag.is_empty() || tag.len() > MAX_TAG_BYTES {
        return Err(format!(
            "a tag has 1 to {MAX_TAG_BYTES} characters, got {}",
            tag.len()
        ));
    }
    if let Some(c) = tag
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '-')))
    {
        return Err(format!(
            "tag `{tag}` has `{c}`: a tag is letters, digits, `_`, `.` and `-`"
        ));
    }
    Ok(())
}

/// `tags` (at `field`) is a short list of valid tags.
pub fn validate(field: &str, tags: &[String]) -> Result<(), SpecError> {
    if tags.len() > MAX_TAGS {
        return Err(bad(
            field,
            format!("at most {MAX_TAGS} tags, got {}", tags.len()),
        ));
    }
    for (i, tag) in tags.iter().enumerate() {
        check_tag(tag).map_err(|reason| bad(format!("{field}[{i}]"), reason))?;
    }
    Ok(())
}

impl CampaignSpec {
    /// The tags scenario `index` needs: the campaign's and the scenario's, sorted, once each.
    pub fn requires_of(&self, index: usize) -> Vec<String> {
        let mut tags: Vec<String> = self.requires.clone();
        if let Some(s) = self.scenarios.get(index) {
            tags.extend(s.requires.iter().cloned());
        }
        tags.sort();
        tags.dedup();
        tags
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tags_are_checked_by_name_and_position() {
        assert!(validate("requires", &["f2808".into(), "lab-2.a_b".into()]).is_ok());
        let e = validate("requires", &["ok".into(), "no space".into()]).unwrap_err();
        assert_eq!(e.field, "requires[1]");
        let e = validate("scenarios[0].requires", &[String::new()]).unwrap_err();
        assert_eq!(e.field, "scenarios[0].requires[0]");
        let many: Vec<String> = (0..17).map(|i| format!("t{i}")).collect();
        assert_eq!(validate("requires", &many).unwrap_err().field, "requires");
    }
}
