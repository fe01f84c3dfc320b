//! Resource names: `skills/{skill}`, `skills/{skill}@{alias}` (bare ids accepted).
use crate::EngineError;

/// A parsed skill name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SkillName {
    /// The `{skill}` id.
    pub id: String,
    /// The `@{alias}` part, if any.
    pub alias: Option<String>,
}

/// Resource name of skill `id`: `skills/{id}`.
pub fn skill_name(id: &str) -> String {
    format!("skills/{id}")
}

/// Checks a skill id: 1-63 characters of `[a-z0-9-_.]`, starting with a letter or digit.
pub fn validate_id(id: &str) -> Result<(), EngineError> {
    let ok_chars = id
        .chars()
        .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || matches!(c, '-' | '_' | '.'));
    let ok_first = id
        .chars()
        .next()
        .is_some_and(|c| c.is_ascii_lowercase() || c.is_ascii_digit());
    if id.is_empty() || id.len() > 63 || !ok_chars || !ok_first {
        return Err(EngineError::InvalidArgument(format!(
            "invalid skill id {id:?}: use 1-63 characters of a-z, 0-9, '-', '_' or '.', starting with a letter or digit"
        )));
    }
    Ok(())
}

/// Checks an alias: 1-63 characters of `[a-z0-9-_]`.
pub fn validate_alias(alias: &str) -> Result<(), EngineError> {
    let ok = !alias.is_empty()
        && alias.len() <= 63
        && alias
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || matches!(c, '-' | '_'));
    if !ok {
        return Err(EngineError::InvalidArgument(format!(
            "invalid alias {alias:?}: use 1-63 characters of a-z, 0-9, '-' or '_'"
        )));
    }
    Ok(())
}

/// Parses `skills/{id}`, `{id}`, and with `allow_alias` also `...@{alias}`.
pub fn parse(name: &str, allow_alias: bool) -> Result<SkillName, EngineError> {
    if name.is_empty() {
        return Err(EngineError::InvalidArgument(
            "skill name is empty: give `skills/{id}` or `{id}`".into(),
        ));
    }
    let rest = name.strip_prefix("skills/").unwrap_or(name);
    let (id, alias) = match rest.split_once('@') {
        Some((id, alias)) => {
            if !allow_alias {
                return Err(EngineError::InvalidArgument(format!(
                    "{name:?}: aliases (`@{alias}`) can only be read; name the skill without `@`"
                )));
            }
            validate_alias(alias)?;
            (id, Some(alias.to_string()))
        }
        None => (rest, None),
    };
    validate_id(id)
        .map_err(|e| EngineError::InvalidArgument(format!("skill name {name:?}: {e}")))?;
    Ok(SkillName {
        id: id.to_string(),
        alias,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_names() {
        assert_eq!(parse("skills/a-1", false).unwrap().id, "a-1");
        assert_eq!(parse("a.b_c", false).unwrap().id, "a.b_c");
        let n = parse("skills/x@prod", true).unwrap();
        assert_eq!((n.id.as_str(), n.alias.as_deref()), ("x", Some("prod")));
        assert!(parse("skills/x@prod", false).is_err());
        for bad in [
            "",
            "skills/",
            "-x",
            "X",
            "a/b",
            "a b",
            &"a".repeat(64),
            "x@",
            "x@A",
        ] {
            assert!(parse(bad, true).is_err(), "{bad}");
        }
    }
}
