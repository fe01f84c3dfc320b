//! Resource names: `skills/{skill}`, `skills/{skill}@{alias}` (bare ids accepted).
use crate::EngineError;

/// Most bytes of user input quoted in a message (after escaping).
pub const QUOTE_CHARS: usize = 64;

/// User input as it is echoed in error messages and logs: in double quotes
/// with Rust-style escapes, at most [`QUOTE_CHARS`] bytes of it, then
/// `…(N bytes)` when it was longer. Every message that echoes a name, etag,
/// alias, page token or id goes through this, so a status message stays
/// short whatever the client sent.
pub fn quote(s: &str) -> String {
    let mut out = String::with_capacity(QUOTE_CHARS + 2);
    out.push('"');
    for c in s.chars() {
        let esc: String = c.escape_debug().collect();
        if out.len() - 1 + esc.len() > QUOTE_CHARS {
            out.push('"');
            out.push_str(&format!("…({} bytes)", s.len()));
            return out;
        }
        out.push_str(&esc);
    }
    out.push('"');
    out
}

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
            "invalid skill id {}: use 1-63 characters of a-z, 0-9, '-', '_' or '.', starting with a letter or digit",
            quote(id)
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
            "invalid alias {}: use 1-63 characters of a-z, 0-9, '-' or '_'",
            quote(alias)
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
                    "{}: aliases (`@alias`) can only be read; name the skill without `@`",
                    quote(name)
                )));
            }
            validate_alias(alias)?;
            (id, Some(alias.to_string()))
        }
        None => (rest, None),
    };
    validate_id(id)
        .map_err(|e| EngineError::InvalidArgument(format!("skill name {}: {e}", quote(name))))?;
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
        assert_eq!(quote("a\"b"), "\"a\\\"b\"");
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

    #[test]
    fn quotes_a_short_prefix() {
        assert_eq!(quote("abc"), "\"abc\"");
        let long = "x".repeat(1 << 20);
        let q = quote(&long);
        assert!(
            q.starts_with(&format!("\"{}\"", "x".repeat(QUOTE_CHARS))),
            "{q}"
        );
        assert!(q.ends_with("…(1048576 bytes)"), "{q}");
        // escapes count towards the limit; multi-byte characters are not split
        let q = quote(&"\u{1}é".repeat(100));
        assert!(q.len() < QUOTE_CHARS + 40, "{q}");
        assert!(q.ends_with("…(300 bytes)"), "{q}");
    }
}
