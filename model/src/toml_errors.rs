//! TOML parse errors in one line that names the line: `line N: message` (every TOML file of the
//! project, geometries, scenarios and design studies, reports its errors this way).

/// `line N: message` for an error of `toml::from_str(text)` (line 0 when the error has no place).
pub fn describe_toml_error(text: &str, error: &toml::de::Error) -> String {
    let line = error
        .span()
        .map_or(0, |span| text[..span.start.min(text.len())].matches('\n').count() + 1);
    format!("line {line}: {}", error.message().trim())
}
