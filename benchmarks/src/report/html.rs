//! The HTML of the report's pages: escaping, the page frame, tables and the score colours.

use std::fmt::Write;

/// The style sheet and the script every page links (written once at the site's root).
pub const STYLE: &str = include_str!("report.css");
/// Sorting and filtering of the tables marked `sortable` / `data-filter` (no other behaviour;
/// every page reads fine without it).
pub const SCRIPT: &str = include_str!("report.js");

/// `text` escaped for HTML text and attribute values.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// A whole page: `root` is the relative path from the page to the site's root (`""`, `"../"`,
/// …), `crumbs` the links of the breadcrumb (relative to the page) before `title`.
pub fn page(root: &str, title: &str, crumbs: &[(String, String)], body: &str) -> String {
    let mut nav = format!("<a href=\"{root}index.html\">report</a>");
    for (href, text) in crumbs {
        let _ = write!(nav, " › <a href=\"{}\">{}</a>", escape(href), escape(text));
    }
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>{t} · valveless report</title>\n<link rel=\"stylesheet\" href=\"{root}report.css\">\n\
         <script src=\"{root}report.js\" defer></script>\n</head>\n<body>\n<nav>{nav} › {t}</nav>\n\
         <main>\n<h1>{t}</h1>\n{body}</main>\n</body>\n</html>\n",
        t = escape(title),
    )
}

/// A table cell that sorts by `value` (see [`SCRIPT`]) and shows `html`.
pub fn cell(value: f64, html: &str) -> String {
    format!("<td class=\"num\" data-value=\"{}\">{html}</td>", sort_value(value))
}

/// A sortable number cell with `digits` decimals ("–" for a non-finite value).
pub fn number(value: f64, digits: usize) -> String {
    cell(value, &fixed(value, digits))
}

/// `value` with `digits` decimals, "–" if it is not finite.
pub fn fixed(value: f64, digits: usize) -> String {
    if value.is_finite() {
        format!("{value:.digits$}")
    } else {
        "–".into()
    }
}

/// A value for `data-value`: non-finite values sort last.
fn sort_value(value: f64) -> String {
    if value.is_finite() {
        format!("{value}")
    } else {
        "-1e308".into()
    }
}

/// The background of a score 0…100 in the score matrix: red through yellow to green.
pub fn score_color(score: f64) -> String {
    let s = if score.is_finite() {
        score.clamp(0.0, 100.0)
    } else {
        0.0
    };
    format!("hsl({:.0}, 70%, {:.0}%)", 1.2 * s, 80.0 - 0.1 * s)
}

/// A horizontal bar of a [low, high] interval on the 0…100 score axis, with the estimate as a
/// tick (pure HTML and CSS).
pub fn interval_bar(estimate: f64, [low, high]: [f64; 2]) -> String {
    let pct = |v: f64| if v.is_finite() { v.clamp(0.0, 100.0) } else { 0.0 };
    format!(
        "<span class=\"bar\" title=\"95% CI [{low:.1}, {high:.1}]\"><span class=\"ci\" style=\"left:{:.1}%;width:{:.1}%\"></span>\
         <span class=\"est\" style=\"left:{:.1}%\"></span></span>",
        pct(low),
        (pct(high) - pct(low)).max(0.3),
        pct(estimate)
    )
}

/// A file or directory name for `text` (a controller spec or scenario name): ASCII letters,
/// digits, `-`, `_` and `.` kept, anything else `_` (`policy:policies/ppo+vl` →
/// `policy_policies_ppo_vl`).
pub fn slug(text: &str) -> String {
    let s: String = text
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() || s.starts_with('.') {
        format!("_{s}")
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_escaped_and_names_become_safe_file_names() {
        assert_eq!(escape("<a href=\"x\">&'"), "&lt;a href=&quot;x&quot;&gt;&amp;&#39;");
        assert_eq!(slug("policy:policies/ppo+vl"), "policy_policies_ppo_vl");
        assert_eq!(slug("../x"), "_.._x");
        assert_eq!(slug(""), "_");
        assert_eq!(fixed(f64::NAN, 1), "–");
    }
}
