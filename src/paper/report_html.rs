//! `report.html`: the report as one self-contained page. The Markdown report is rendered with its
//! tables, and every figure it links (a PNG beside it) is embedded as a `data:` URI, so the page
//! can be mailed or archived without its folder.

use std::path::Path;

use base64::Engine;
use pulldown_cmark::{CowStr, Event, Options, Parser, Tag, html};

use crate::cli_error::CliError;

const STYLE: &str = "body{font-family:system-ui,sans-serif;line-height:1.45;max-width:62em;margin:2em auto;padding:0 1em;color:#222}\
table{border-collapse:collapse;margin:1em 0}th,td{border:1px solid #bbb;padding:.25em .6em;text-align:right}\
th{background:#eee}td:first-child,th:first-child{text-align:left}img{max-width:100%;display:block;margin:1em 0}\
code{background:#f3f3f3;padding:0 .2em}em{color:#444}";

/// Renders `markdown` (whose figures are paths relative to `folder`) to `path`.
pub fn write(folder: &Path, markdown: &str, path: &Path) -> Result<(), CliError> {
    let mut failure = None;
    let events = Parser::new_ext(markdown, Options::ENABLE_TABLES).map(|event| match event {
        Event::Start(Tag::Image {
            link_type,
            dest_url,
            title,
            id,
        }) => {
            let figure = folder.join(dest_url.as_ref());
            let data_url = match std::fs::read(&figure) {
                Ok(bytes) => format!(
                    "data:image/png;base64,{}",
                    base64::engine::general_purpose::STANDARD.encode(bytes)
                ),
                Err(e) => {
                    failure.get_or_insert(CliError::io(&figure, e));
                    String::new()
                }
            };
            Event::Start(Tag::Image {
                link_type,
                dest_url: CowStr::from(data_url),
                title,
                id,
            })
        }
        other => other,
    });
    let mut body = String::new();
    html::push_html(&mut body, events);
    if let Some(e) = failure {
        return Err(e);
    }
    let page = format!(
        "<!doctype html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>lantern: the paper reproduced</title>\n\
         <style>{STYLE}</style>\n</head>\n<body>\n<main>\n{body}</main>\n</body>\n</html>\n"
    );
    std::fs::write(path, page).map_err(|e| CliError::io(path, e))
}
