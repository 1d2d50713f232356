//! The README's recipes and the binaries' `--help` examples as data, for `tests/tests/readme.rs`,
//! which runs each as written. Pure text processing: nothing here runs anything.
//!
//! What counts as a recipe in README.md:
//! * every line of a fenced `sh` block (comments stripped; indented lines continue the one
//!   before, as a usage synopsis wraps), and every fenced `python` block; a `text` block is
//!   not run, and a fence with any other (or no) language is an error, so nothing slips by;
//! * an inline code span that starts with a program (`sitl`, `target/release/...`,
//!   `scripts/...`, `cargo`, ...; or any word followed by an option), a `--flag` span (the flag
//!   must exist), and an inline Python call, which is an error (a snippet belongs in a block);
//! * a bullet of the "Ground stations" section (`* NAME: ...`): a ground-station client, with
//!   its code spans in order (MAVProxy's command, then its console commands).

/// One recipe and where it was found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Found {
    /// 1-based line in the file (or 0 for a --help example).
    pub line: usize,
    /// The `## ` section it is in.
    pub section: String,
    pub recipe: Recipe,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Recipe {
    /// A shell command line, as written.
    Shell(String),
    /// A fenced `python` block.
    Python(String),
    /// A `--flag ...` span.
    Flag(String),
    /// A ground-station bullet: the client's name and the bullet's code spans in order.
    Client { name: String, spans: Vec<String> },
}

/// Programs a code span may start with (besides paths under `scripts/`, `target/release/`, `.ci/`, `./`).
const PROGRAMS: &[&str] = &[
    "sitl",
    "sitl-bench",
    "autopilot",
    "simulator",
    "qball-paper",
    "cargo",
    "python",
    "python3",
    "pip",
    "mavproxy.py",
    "jq",
    "sh",
    "bash",
];

/// Whether a code span is a command line.
pub fn is_command(span: &str) -> bool {
    let mut words = span.split_whitespace();
    let Some(first) = words.next() else {
        return false;
    };
    if PROGRAMS.contains(&first)
        || ["scripts/", "target/release/", ".ci/", "./"]
            .iter()
            .any(|p| first.starts_with(p))
    {
        return true;
    }
    // `tool -x ...`: an unknown program with options is a command too (and then an unknown one).
    let word = first
        .chars()
        .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || "._-".contains(c))
        && first.starts_with(|c: char| c.is_ascii_lowercase());
    word && words.any(|w| w.starts_with('-'))
}

/// `name(...)` or `a.b(...)...`: Python (or Rust) called inline.
fn is_inline_call(span: &str) -> bool {
    let head: String = span
        .chars()
        .take_while(|c| c.is_alphanumeric() || *c == '_' || *c == '.')
        .collect();
    !head.is_empty()
        && span[head.len()..].starts_with('(')
        && span.trim_end().ends_with(')')
        && head.starts_with(|c: char| c.is_alphabetic() || c == '_')
}

/// The code spans of a paragraph (a span may wrap across lines).
pub fn code_spans(text: &str) -> Vec<String> {
    code_spans_at(text).into_iter().map(|(_, s)| s).collect()
}

/// The code spans of a paragraph with the line (0-based, in the paragraph) each starts on.
fn code_spans_at(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let mut at = 0;
    while let Some(start) = text[at..].find('`') {
        let open = at + start + 1;
        let Some(end) = text[open..].find('`') else {
            break;
        };
        let line = text[..open].matches('\n').count();
        let span = &text[open..open + end];
        out.push((line, span.split_whitespace().collect::<Vec<_>>().join(" ")));
        at = open + end + 1;
    }
    out
}

/// Strips a shell comment (`#` at the start or after a blank, outside quotes).
fn strip_comment(line: &str) -> &str {
    let (mut single, mut double) = (false, false);
    let mut prev_blank = true;
    for (i, c) in line.char_indices() {
        match c {
            '\'' if !double => single = !single,
            '"' if !single => double = !double,
            '#' if !single && !double && prev_blank => return line[..i].trim_end(),
            _ => {}
        }
        prev_blank = c.is_whitespace();
    }
    line.trim_end()
}

/// Command lines of a fenced `sh` block: comments stripped, indented lines (and lines after a
/// trailing backslash) joined to the line before, blank lines dropped.
pub fn shell_lines(block: &str) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    let mut joining = false;
    for raw in block.lines() {
        let line = strip_comment(raw);
        if line.trim().is_empty() {
            joining = false;
            continue;
        }
        let continued = joining || raw.starts_with(char::is_whitespace);
        let (text, more) = match line.strip_suffix('\\') {
            Some(t) => (t.trim_end(), true),
            None => (line, false),
        };
        match out.last_mut() {
            Some(last) if continued => {
                last.push(' ');
                last.push_str(text.trim());
            }
            _ => out.push(text.trim().to_string()),
        }
        joining = more;
    }
    out
}

/// Every recipe of a Markdown file, or the reasons it cannot be read (each names its line).
pub fn readme_recipes(md: &str) -> Result<Vec<Found>, Vec<String>> {
    let mut found = Vec::new();
    let mut errors = Vec::new();
    let mut section = String::new();
    let lines: Vec<&str> = md.lines().collect();
    let mut i = 0;
    // A paragraph or bullet being collected: its first line and text.
    let mut para: Option<(usize, String)> = None;
    while i < lines.len() {
        let l = lines[i];
        let t = l.trim_start();
        if let Some(lang) = t.strip_prefix("```") {
            flush(&mut para, &section, &mut found, &mut errors);
            let indent = l.len() - t.len();
            // The fence's own line, 1-based.
            let start = i + 1;
            let mut body = String::new();
            i += 1;
            while i < lines.len() && lines[i].trim() != "```" {
                let b = lines[i];
                body.push_str(
                    b.get(indent.min(b.len() - b.trim_start().len())..)
                        .unwrap_or(""),
                );
                body.push('\n');
                i += 1;
            }
            if i == lines.len() {
                errors.push(format!("line {start}: a fenced block that never closes"));
            }
            match lang.trim() {
                "sh" => {
                    for cmd in shell_lines(&body) {
                        found.push(Found {
                            line: start,
                            section: section.clone(),
                            recipe: Recipe::Shell(cmd),
                        });
                    }
                }
                "python" => found.push(Found {
                    line: start,
                    section: section.clone(),
                    recipe: Recipe::Python(body),
                }),
                "text" => {}
                other => errors.push(format!(
                    "line {start}: a fenced block with language {other:?}: mark it `sh` or \
                     `python` (run by the test) or `text` (not a recipe)"
                )),
            }
            i += 1;
            continue;
        }
        if let Some(h) = l.strip_prefix("## ") {
            flush(&mut para, &section, &mut found, &mut errors);
            section = h.trim().to_string();
        } else if l.trim().is_empty() || l.starts_with('#') || l.starts_with('|') {
            flush(&mut para, &section, &mut found, &mut errors);
            if l.starts_with('|') {
                // A table row is a paragraph of its own.
                scan_paragraph(i + 1, &section, l, &mut found, &mut errors);
            }
        } else if l.starts_with("* ") || l.starts_with("- ") {
            flush(&mut para, &section, &mut found, &mut errors);
            para = Some((i + 1, l.to_string()));
        } else {
            match &mut para {
                Some((_, text)) => {
                    text.push('\n');
                    text.push_str(l);
                }
                None => para = Some((i + 1, l.to_string())),
            }
        }
        i += 1;
    }
    flush(&mut para, &section, &mut found, &mut errors);
    if errors.is_empty() {
        Ok(found)
    } else {
        Err(errors)
    }
}

fn flush(
    para: &mut Option<(usize, String)>,
    section: &str,
    found: &mut Vec<Found>,
    errors: &mut Vec<String>,
) {
    if let Some((line, text)) = para.take() {
        scan_paragraph(line, section, &text, found, errors);
    }
}

fn scan_paragraph(
    line: usize,
    section: &str,
    text: &str,
    found: &mut Vec<Found>,
    errors: &mut Vec<String>,
) {
    let spans = code_spans(text);
    let bullet = text.strip_prefix("* ").or_else(|| text.strip_prefix("- "));
    if let (Some(b), true) = (bullet, section == "Ground stations") {
        let name: String = b
            .chars()
            .take_while(|c| !":,(".contains(*c))
            .collect::<String>()
            .trim()
            .to_string();
        found.push(Found {
            line,
            section: section.into(),
            recipe: Recipe::Client {
                name,
                spans: spans.clone(),
            },
        });
        if b.starts_with("MAVProxy") {
            // Its spans are MAVProxy's command and console commands, run by the client.
            return;
        }
    }
    for (offset, s) in code_spans_at(text) {
        let line = line + offset;
        let recipe = if s.starts_with("--") {
            Recipe::Flag(s)
        } else if is_command(&s) {
            Recipe::Shell(s)
        } else if is_inline_call(&s) {
            errors.push(format!(
                "line {line}: inline code {s:?} looks like a call: put a snippet in a fenced \
                 `python` block so that the test runs it"
            ));
            continue;
        } else {
            continue;
        };
        found.push(Found {
            line,
            section: section.into(),
            recipe,
        });
    }
}

/// The `Examples:` (or `Example:`) lines of a `--help` text, a trailing `   (comment)` cut.
pub fn help_examples(help: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut inside = false;
    for l in help.lines() {
        if l.trim_end() == "Examples:" || l.trim_end() == "Example:" {
            inside = true;
            continue;
        }
        if inside {
            if !l.starts_with("  ") || l.trim().is_empty() {
                inside = false;
                continue;
            }
            let mut cmd = l.trim();
            if let Some(p) = cmd.find("  (") {
                if cmd.ends_with(')') {
                    cmd = cmd[..p].trim_end();
                }
            }
            out.push(cmd.to_string());
        }
    }
    out
}

/// A usage synopsis: `PROGRAM BASE... [ALT | ALT] [--flag VALUE|VALUE] ...`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Synopsis {
    pub program: String,
    /// Arguments outside brackets.
    pub base: Vec<String>,
    /// Every alternative of every bracketed group, a value list `a|b` expanded
    /// (`--speed 1|N|max` gives `--speed 1`, `--speed N`, `--speed max`).
    pub alternatives: Vec<String>,
}

/// Whether a command line is a synopsis (has a bracketed optional group).
pub fn is_synopsis(cmd: &str) -> bool {
    cmd.contains(" [")
}

pub fn parse_synopsis(cmd: &str) -> Result<Synopsis, String> {
    let mut program = None;
    let mut base = Vec::new();
    let mut alternatives = Vec::new();
    let chars: Vec<char> = cmd.chars().collect();
    let mut i = 0;
    let mut word = String::new();
    let push_word = |word: &mut String, program: &mut Option<String>, base: &mut Vec<String>| {
        if !word.is_empty() {
            if program.is_none() {
                *program = Some(std::mem::take(word));
            } else {
                base.push(std::mem::take(word));
            }
        }
    };
    while i < chars.len() {
        let c = chars[i];
        if c == '[' && word.is_empty() {
            // A group: to its matching bracket.
            let mut depth = 0;
            let start = i + 1;
            let mut end = None;
            for (j, &d) in chars.iter().enumerate().skip(i) {
                match d {
                    '[' => depth += 1,
                    ']' => {
                        depth -= 1;
                        if depth == 0 {
                            end = Some(j);
                            break;
                        }
                    }
                    _ => {}
                }
            }
            let end = end.ok_or_else(|| format!("unbalanced [ in {cmd:?}"))?;
            let group: String = chars[start..end].iter().collect();
            for alt in group.split(" | ") {
                let words: Vec<&str> = alt.split_whitespace().collect();
                match words.as_slice() {
                    [flag, value, rest @ ..] if value.contains('|') && !value.contains('[') => {
                        for v in value.split('|') {
                            let mut a = vec![*flag, v];
                            a.extend(rest);
                            alternatives.push(a.join(" "));
                        }
                    }
                    _ => alternatives.push(words.join(" ")),
                }
            }
            i = end + 1;
            continue;
        }
        if c.is_whitespace() {
            push_word(&mut word, &mut program, &mut base);
        } else {
            word.push(c);
        }
        i += 1;
    }
    push_word(&mut word, &mut program, &mut base);
    let program = program.ok_or_else(|| format!("no program in {cmd:?}"))?;
    Ok(Synopsis {
        program,
        base,
        alternatives,
    })
}

/// The summary keys the README promises: those named in the sentence that contains `anchor`
/// (up to its end), outside parentheses.
pub fn keys_after(md: &str, anchor: &str, until: &str) -> Result<Vec<String>, String> {
    let flat = md.split_whitespace().collect::<Vec<_>>().join(" ");
    let start = flat.find(anchor).ok_or_else(|| {
        format!("README.md no longer says {anchor:?}, where the test reads the summary keys")
    })?;
    let rest = &flat[start..];
    let end = rest
        .find(until)
        .ok_or_else(|| format!("README.md: no {until:?} after {anchor:?}"))?;
    let mut text = String::new();
    let mut depth = 0;
    for c in rest[..end].chars() {
        match c {
            '(' => depth += 1,
            ')' => depth -= 1,
            _ if depth == 0 => text.push(c),
            _ => {}
        }
    }
    Ok(code_spans(&text)
        .into_iter()
        .filter(|k| {
            k.chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fenced_blocks_inline_commands_flags_and_clients_are_found() {
        let md = "intro `sitl --scenario hover` and `out/summary.json` and `--seed N`\n\
                  \n\
                  ```sh\n\
                  scripts/fly.sh     # a comment\n\
                  target/release/sitl [--speed 1|N|max]\n\
                  \x20                   [--gcs URL ... | --no-gcs]\n\
                  \x20                   # only a comment\n\
                  ```\n\
                  \n\
                  ```text\n\
                  a diagram\n\
                  ```\n\
                  \n\
                  ## Ground stations\n\
                  \n\
                  * MAVProxy: `mavproxy.py --master udpin:127.0.0.1:14550`, then `wp load FILE`,\n\
                  \x20 `arm throttle`.\n\
                  * pymavlink:\n\
                  \x20 ```python\n\
                  \x20 import x\n\
                  \x20 ```\n";
        let f = readme_recipes(md).unwrap();
        let r: Vec<&Recipe> = f.iter().map(|f| &f.recipe).collect();
        assert_eq!(
            r,
            [
                &Recipe::Shell("sitl --scenario hover".into()),
                &Recipe::Flag("--seed N".into()),
                &Recipe::Shell("scripts/fly.sh".into()),
                &Recipe::Shell(
                    "target/release/sitl [--speed 1|N|max] [--gcs URL ... | --no-gcs]".into()
                ),
                &Recipe::Client {
                    name: "MAVProxy".into(),
                    spans: vec![
                        "mavproxy.py --master udpin:127.0.0.1:14550".into(),
                        "wp load FILE".into(),
                        "arm throttle".into()
                    ]
                },
                &Recipe::Client {
                    name: "pymavlink".into(),
                    spans: vec![]
                },
                &Recipe::Python("import x\n".into()),
            ]
        );
        assert_eq!(f[0].line, 1);
        assert_eq!(f[4].section, "Ground stations");
    }

    #[test]
    fn an_unmarked_fence_and_an_inline_call_are_errors() {
        let e = readme_recipes("```\nx\n```\n\nsee `System().connect(a=1)`\n").unwrap_err();
        assert_eq!(e.len(), 2, "{e:?}");
        assert!(e[0].contains("line 1") && e[0].contains("text"), "{e:?}");
        assert!(e[1].contains("System().connect"), "{e:?}");
    }

    #[test]
    fn commands_are_told_from_paths_and_names() {
        for c in [
            "sitl",
            "target/release/sitl",
            "scripts/fly.sh --mission x",
            "cargo bench -p autopilot",
            ".ci/run",
            "rm -rf out",
        ] {
            assert!(is_command(c), "{c}");
        }
        for c in [
            "autopilot/src/commander/",
            "out/logs/",
            "m.flightmode",
            "wp load FILE",
            "NAV_ACC_RAD",
            "~/.local/state/x",
            "target/test-tmp",
        ] {
            assert!(!is_command(c), "{c}");
        }
    }

    #[test]
    fn a_multi_line_span_and_shell_comments() {
        assert_eq!(
            code_spans("a `scripts/fly.sh --scenario box\n--controller se3`, b"),
            ["scripts/fly.sh --scenario box --controller se3"]
        );
        assert_eq!(
            shell_lines("x \"$(ls a | head -n 1)\"   # text # more\n"),
            ["x \"$(ls a | head -n 1)\""]
        );
    }

    #[test]
    fn help_examples_lose_their_trailing_remarks() {
        let help = "Usage: x\n\nExamples:\n  sitl --scenario hover\n  sitl --log-dir logs/    (prints the path)\n\nScenarios: ...\n";
        assert_eq!(
            help_examples(help),
            ["sitl --scenario hover", "sitl --log-dir logs/"]
        );
    }

    #[test]
    fn synopsis_alternatives_are_expanded() {
        let s = parse_synopsis(
            "target/release/sitl [--scenario hover|box | --mission FILE] [--speed 1|N|max] \
             [--wind SPEED[:FROM_DEG[:GUST]]] [--gcs URL ... | --no-gcs]",
        )
        .unwrap();
        assert_eq!(s.program, "target/release/sitl");
        assert!(s.base.is_empty());
        assert_eq!(
            s.alternatives,
            [
                "--scenario hover",
                "--scenario box",
                "--mission FILE",
                "--speed 1",
                "--speed N",
                "--speed max",
                "--wind SPEED[:FROM_DEG[:GUST]]",
                "--gcs URL ...",
                "--no-gcs"
            ]
        );
        let q = parse_synopsis("sitl --scenario qball-paper [--seed N] [--work-dir DIR]").unwrap();
        assert_eq!(q.base, ["--scenario", "qball-paper"]);
        assert_eq!(q.alternatives, ["--seed N", "--work-dir DIR"]);
    }

    #[test]
    fn summary_keys_skip_the_values_in_parentheses() {
        let md = "The summary holds at least `outcome` (`landed` | `crashed`), `seed`, plus more.";
        assert_eq!(
            keys_after(md, "holds at least", "plus").unwrap(),
            ["outcome", "seed"]
        );
    }
}
