//! Structure-aware fuzzing of the files users hand the tools (issue 18): QGC plans (JSON),
//! WPL 110 waypoint files, world files (JSON5), vehicle files (TOML) and flight logs (MCAP,
//! into `autopilot review`). Each input is a real file with one to three seeded mutations:
//! for text, a number replaced by one of [`HOSTILE_NUMBERS`] (NaN, infinities, 1e308,
//! subnormals, -0, huge integers), a line deleted, doubled or swapped, a string emptied, a
//! byte flipped, a cut; for MCAP, bytes flipped, spans cut, doubled or zeroed, the file
//! truncated. The parser must return (Ok or an error with a message), never panic; a text
//! that parses is then used as the tools use it (a vehicle builds the simulator and the
//! autopilot, a world its collision monitor), which must not panic either.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use link::rng::SplitMix64;

/// What a mutation may put where a number was.
pub const HOSTILE_NUMBERS: &[&str] = &[
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e-45",
    "-0",
    "0",
    "-1",
    "99999999999999999999",
    "3.4e38",
    "-3.4e38",
    "1e999",
    "0.000001",
];

/// The kinds of file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Plan,
    Wpl,
    World,
    Vehicle,
    Mcap,
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::Plan => "plan",
            Kind::Wpl => "wpl",
            Kind::World => "world",
            Kind::Vehicle => "vehicle",
            Kind::Mcap => "mcap",
        }
    }
}

/// What a run did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Stats {
    pub inputs: u64,
    /// Parsed (and then used without a panic).
    pub accepted: u64,
    /// Refused with an error message.
    pub refused: u64,
    /// Inputs that panicked, with the panic's message (empty: none).
    pub panics: Vec<String>,
    /// Refusals whose message was empty.
    pub silent_refusals: u64,
}

impl Stats {
    pub fn add(&mut self, other: &Stats) {
        self.inputs += other.inputs;
        self.accepted += other.accepted;
        self.refused += other.refused;
        self.silent_refusals += other.silent_refusals;
        self.panics.extend(other.panics.iter().cloned());
    }
}

/// Fuzzes `count` mutations of `seed_file` (of `kind`) with the random stream `seed`; `scratch`
/// holds the temporary files (MCAP is read from a file).
pub fn run(kind: Kind, seed_file: &Path, seed: u64, count: u64, scratch: &Path) -> Stats {
    let original =
        std::fs::read(seed_file).unwrap_or_else(|e| panic!("reading {}: {e}", seed_file.display()));
    let mut rng = SplitMix64::new(seed ^ 0x4655_5a5a);
    let mut stats = Stats::default();
    let tmp: PathBuf = scratch.join(format!("fuzz-{}-{seed}.{}", kind.name(), ext(kind)));
    for i in 0..count {
        let bytes = match kind {
            Kind::Mcap => mutate_binary(&original, &mut rng),
            _ => mutate_text(&String::from_utf8_lossy(&original), &mut rng).into_bytes(),
        };
        stats.inputs += 1;
        let result = catch_unwind(AssertUnwindSafe(|| check(kind, &bytes, &tmp)));
        match result {
            Ok(Ok(())) => stats.accepted += 1,
            Ok(Err(msg)) => {
                stats.refused += 1;
                if msg.trim().is_empty() {
                    stats.silent_refusals += 1;
                }
            }
            Err(p) => {
                let what = p
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                let keep = scratch.join(format!("panic-{}-{seed}-{i}.{}", kind.name(), ext(kind)));
                let _ = std::fs::write(&keep, &bytes);
                stats
                    .panics
                    .push(format!("{} ({}): {what}", keep.display(), kind.name()));
            }
        }
    }
    let _ = std::fs::remove_file(&tmp);
    stats
}

fn ext(kind: Kind) -> &'static str {
    match kind {
        Kind::Plan => "plan",
        Kind::Wpl => "waypoints",
        Kind::World => "json",
        Kind::Vehicle => "toml",
        Kind::Mcap => "mcap",
    }
}

/// Parses one input as the tools do; Err: the refusal's message.
fn check(kind: Kind, bytes: &[u8], tmp: &Path) -> Result<(), String> {
    let text = || String::from_utf8_lossy(bytes).into_owned();
    match kind {
        Kind::Plan => missions::plan::parse_plan(&text())
            .map(|_| ())
            .map_err(|e| e.to_string()),
        Kind::Wpl => missions::wpl::WaypointFile::parse(&text())
            .map(|f| {
                let _ = f.to_plan();
            })
            .map_err(|e| e.to_string()),
        Kind::World => {
            let w =
                missions::world::World::parse(&text(), "fuzzed.json").map_err(|e| e.to_string())?;
            simulator::world::WorldMonitor::new(w, 0.1)
                .map(|_| ())
                .map_err(|e| e.to_string())
        }
        Kind::Vehicle => {
            let doc = link::airframe::VehicleDoc::parse("fuzzed.toml", &text(), false)
                .map_err(|e| e.to_string())?;
            simulator::Simulation::from_vehicle(&doc, simulator::SimConfig::default())
                .map_err(|e| e.to_string())?;
            autopilot::Autopilot::new(&doc, None, None, None, None)
                .map(|_| ())
                .map_err(|e| e.to_string())
        }
        Kind::Mcap => {
            std::fs::write(tmp, bytes).map_err(|e| e.to_string())?;
            autopilot::log::review::review(tmp)
                .map(|_| ())
                .map_err(|e| e.to_string())
        }
    }
}

fn pick<'a, T>(rng: &mut SplitMix64, v: &'a [T]) -> &'a T {
    &v[(rng.next_u64() % v.len() as u64) as usize]
}

fn below(rng: &mut SplitMix64, n: usize) -> usize {
    (rng.next_u64() % n.max(1) as u64) as usize
}

/// One to three mutations of a text file, each aware of numbers, lines and strings.
pub fn mutate_text(original: &str, rng: &mut SplitMix64) -> String {
    let mut s = original.to_string();
    for _ in 0..1 + below(rng, 3) {
        s = match below(rng, 8) {
            // A number (most of what validation guards) made hostile; twice as likely.
            0 | 1 => replace_number(&s, rng),
            2 => {
                let mut lines: Vec<&str> = s.lines().collect();
                if !lines.is_empty() {
                    lines.remove(below(rng, lines.len()));
                }
                lines.join("\n")
            }
            3 => {
                let mut lines: Vec<&str> = s.lines().collect();
                if !lines.is_empty() {
                    let i = below(rng, lines.len());
                    lines.insert(below(rng, lines.len() + 1), lines[i]);
                }
                lines.join("\n")
            }
            4 => {
                let mut lines: Vec<&str> = s.lines().collect();
                if lines.len() > 1 {
                    let (a, b) = (below(rng, lines.len()), below(rng, lines.len()));
                    lines.swap(a, b);
                }
                lines.join("\n")
            }
            5 => {
                // A quoted string emptied.
                let quotes: Vec<usize> = s.match_indices('"').map(|(i, _)| i).collect();
                if quotes.len() >= 2 {
                    let k = below(rng, quotes.len() / 2) * 2;
                    let (a, b) = (quotes[k], quotes[k + 1]);
                    format!("{}\"\"{}", &s[..a], &s[b + 1..])
                } else {
                    s
                }
            }
            6 => {
                let mut b = s.into_bytes();
                if !b.is_empty() {
                    let i = below(rng, b.len());
                    b[i] ^= 1 << below(rng, 8);
                }
                String::from_utf8_lossy(&b).into_owned()
            }
            _ => {
                let cut = s
                    .char_indices()
                    .map(|(i, _)| i)
                    .nth(below(rng, s.chars().count() + 1))
                    .unwrap_or(s.len());
                s[..cut].to_string()
            }
        };
    }
    s
}

/// A number in `s` (a run of digits with its sign, point and exponent) replaced.
fn replace_number(s: &str, rng: &mut SplitMix64) -> String {
    let b = s.as_bytes();
    let mut spans = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i].is_ascii_digit() {
            let mut start = i;
            if start > 0 && b[start - 1] == b'-' {
                start -= 1;
            }
            while i < b.len() && (b[i].is_ascii_digit() || matches!(b[i], b'.' | b'e' | b'E')) {
                i += 1;
            }
            spans.push((start, i));
        } else {
            i += 1;
        }
    }
    if spans.is_empty() {
        return s.to_string();
    }
    let (a, z) = *pick(rng, &spans);
    format!("{}{}{}", &s[..a], pick(rng, HOSTILE_NUMBERS), &s[z..])
}

/// One to three mutations of a binary file: flips, zeroed or doubled spans, cuts.
pub fn mutate_binary(original: &[u8], rng: &mut SplitMix64) -> Vec<u8> {
    let mut b = original.to_vec();
    for _ in 0..1 + below(rng, 3) {
        if b.is_empty() {
            break;
        }
        let i = below(rng, b.len());
        let n = 1 + below(rng, 64.min(b.len() - i));
        match below(rng, 5) {
            0 => b[i] ^= 1 << below(rng, 8),
            1 => b[i..i + n].fill(0),
            2 => b[i..i + n].fill(0xff),
            3 => {
                let span = b[i..i + n].to_vec();
                b.splice(i..i, span);
            }
            _ => b.truncate(i),
        }
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mutations_change_the_text_and_are_repeatable() {
        let text = "{\"a\": 1.5,\n \"b\": [2, -3],\n \"c\": \"x\"}";
        let mut r1 = SplitMix64::new(3);
        let mut r2 = SplitMix64::new(3);
        let a: Vec<String> = (0..50).map(|_| mutate_text(text, &mut r1)).collect();
        let b: Vec<String> = (0..50).map(|_| mutate_text(text, &mut r2)).collect();
        assert_eq!(a, b, "seeded");
        assert!(a.iter().filter(|m| *m != text).count() > 40);
        assert!(a
            .iter()
            .any(|m| HOSTILE_NUMBERS.iter().any(|n| m.contains(n))));
        let bin = vec![7u8; 100];
        let mut r = SplitMix64::new(1);
        assert!((0..20).any(|_| mutate_binary(&bin, &mut r) != bin));
    }
}
