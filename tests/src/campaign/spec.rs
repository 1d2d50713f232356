//! A campaign's spec: the flights to fly, as a grid over `sitl`'s flight flags and random draws,
//! expanded into one [`FlightInputs`] per flight, each with an id that depends on its inputs
//! only (so a re-run finds what it has flown, whatever else the spec gained).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use serde::{Deserialize, Serialize};

/// One value or a list of them: a list in the spec is a grid axis.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(untagged)]
pub enum OneOrMany<T> {
    One(T),
    Many(Vec<T>),
}

impl<T: Clone> OneOrMany<T> {
    pub fn values(&self) -> Vec<T> {
        match self {
            OneOrMany::One(v) => vec![v.clone()],
            OneOrMany::Many(v) => v.clone(),
        }
    }
}

/// Seeds: `"1..200"` (inclusive), `"1,3,7"`, a number, or a list of numbers.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(untagged)]
pub enum Seeds {
    Text(String),
    One(u64),
    Many(Vec<u64>),
}

impl Seeds {
    pub fn values(&self) -> Result<Vec<u64>> {
        let v = match self {
            Seeds::One(s) => vec![*s],
            Seeds::Many(v) => v.clone(),
            Seeds::Text(t) => parse_seeds(t)?,
        };
        if v.is_empty() {
            bail!("seeds: no seed given");
        }
        Ok(v)
    }
}

/// `A..B` (inclusive), `A..=B`, or a comma-separated list of them and of single seeds.
pub fn parse_seeds(text: &str) -> Result<Vec<u64>> {
    let mut out = vec![];
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let num = |s: &str| -> Result<u64> {
            s.trim().parse::<u64>().map_err(|_| {
                anyhow!("seeds {text:?}: {s:?} is not a seed (expected e.g. 1..200 or 1,3,7)")
            })
        };
        match part.split_once("..") {
            Some((a, b)) => {
                let (a, b) = (num(a)?, num(b.trim_start_matches('='))?);
                if b < a {
                    bail!(
                        "seeds {text:?}: the range {part} is empty (its end is before its start)"
                    );
                }
                if b - a >= 1_000_000 {
                    bail!("seeds {text:?}: {part} is over a million flights");
                }
                out.extend(a..=b);
            }
            None => out.push(num(part)?),
        }
    }
    Ok(out)
}

/// Random draws: every grid point is flown `draws` times, each with values drawn here (a range
/// `[LO, HI]` is drawn uniformly; a list of choices picks one uniformly).
#[derive(Debug, Clone, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Random {
    /// Flights per grid point (default 1).
    pub draws: Option<usize>,
    /// Seed of the draws (default 1); a flight's draw depends on it, on the grid point and on
    /// the draw's number only.
    pub seed: Option<u64>,
    /// Wind speed range, m/s.
    pub wind_speed: Option<[f64; 2]>,
    /// Direction the wind blows from, degrees (default 0..360 when a speed range is given).
    pub wind_from: Option<[f64; 2]>,
    /// Gust sigma range, m/s (default none).
    pub gust_sigma: Option<[f64; 2]>,
    pub vehicle: Option<Vec<String>>,
    pub mission: Option<Vec<PathBuf>>,
    pub world: Option<Vec<PathBuf>>,
    pub controller: Option<Vec<String>>,
    pub state_source: Option<Vec<String>>,
    pub faults: Option<Vec<Vec<String>>>,
}

/// A campaign spec file (TOML or JSON). Every flight key takes one value or a list (a list is
/// a grid axis: every combination is flown).
#[derive(Debug, Clone, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Spec {
    pub name: Option<String>,
    pub scenario: Option<OneOrMany<String>>,
    pub mission: Option<OneOrMany<PathBuf>>,
    pub world: Option<OneOrMany<PathBuf>>,
    pub explore: Option<bool>,
    pub vehicle: Option<OneOrMany<String>>,
    pub controller: Option<OneOrMany<String>>,
    pub state_source: Option<OneOrMany<String>>,
    pub gps: Option<OneOrMany<String>>,
    pub camera: Option<String>,
    pub home: Option<OneOrMany<String>>,
    pub wind: Option<OneOrMany<String>>,
    pub seeds: Option<Seeds>,
    /// Faults every flight gets (as `sitl --fault`, repeatable).
    pub fault: Option<Vec<String>>,
    /// A grid axis of fault sets: `[[], ["gps-off@20"], ["motor1-off@30"]]`.
    pub faults: Option<Vec<Vec<String>>>,
    /// Autopilot parameters every flight gets (`sitl --param NAME=VALUE`, repeatable), e.g.
    /// `["NAV_DLL_ACT=2"]`.
    pub param: Option<Vec<String>>,
    /// Simulated-seconds limit of each flight (`sitl --timeout`).
    pub timeout: Option<f64>,
    /// `sitl --speed` of each flight (default max).
    pub speed: Option<String>,
    /// Vehicles per flight (`sitl --instances`): a flight of N vehicles, each its own
    /// simulator and autopilot, scored by the worst of them.
    pub instances: Option<OneOrMany<u8>>,
    pub random: Option<Random>,
    /// How many of the worst flights keep their flight logs (default 10).
    pub keep_logs: Option<usize>,
    /// The summary key that ranks the flights after their outcome (a failed flight is worse
    /// than any landed one). Default: `max_cross_track_m` when flights have it, else
    /// `goal_error_m`, else `max_tracking_error_m`.
    pub worst_by: Option<String>,
}

impl Spec {
    /// Reads a spec file; relative paths in it are taken from the file's directory.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading the campaign spec {}", path.display()))?;
        let json = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("json"));
        let mut spec: Spec = if json {
            serde_json::from_str(&text)
                .map_err(|e| anyhow!("campaign spec {}: {e}", path.display()))?
        } else {
            toml::from_str(&text).map_err(|e| anyhow!("campaign spec {}: {e}", path.display()))?
        };
        let base = path.parent().unwrap_or(Path::new(""));
        spec.rebase(base);
        Ok(spec)
    }

    /// Makes the spec's relative mission and world paths relative to `base`, and absolute (a
    /// campaign directory's spec is read again from any directory: a resumed run, a Slurm task).
    pub fn rebase(&mut self, base: &Path) {
        let fix = |p: &mut PathBuf| {
            let joined = if p.is_relative() {
                base.join(&*p)
            } else {
                p.clone()
            };
            *p = std::path::absolute(&joined).unwrap_or(joined);
        };
        for axis in [&mut self.mission, &mut self.world].into_iter().flatten() {
            match axis {
                OneOrMany::One(p) => fix(p),
                OneOrMany::Many(v) => v.iter_mut().for_each(fix),
            }
        }
        if let Some(r) = &mut self.random {
            for v in [&mut r.mission, &mut r.world].into_iter().flatten() {
                v.iter_mut().for_each(fix);
            }
        }
    }

    /// `other`'s keys replace this spec's (the command line over the file).
    pub fn overlay(mut self, other: Spec) -> Spec {
        macro_rules! take {
            ($($f:ident),*) => { $( if other.$f.is_some() { self.$f = other.$f; } )* };
        }
        take!(
            name,
            scenario,
            mission,
            world,
            explore,
            vehicle,
            controller,
            state_source,
            gps,
            camera,
            home,
            wind,
            seeds,
            fault,
            faults,
            param,
            timeout,
            speed,
            instances,
            keep_logs,
            worst_by
        );
        if let Some(r) = other.random {
            let mut mine = self.random.unwrap_or_default();
            macro_rules! take_r {
                ($($f:ident),*) => { $( if r.$f.is_some() { mine.$f = r.$f; } )* };
            }
            take_r!(
                draws,
                seed,
                wind_speed,
                wind_from,
                gust_sigma,
                vehicle,
                mission,
                world,
                controller,
                state_source,
                faults
            );
            self.random = Some(mine);
        }
        self
    }
}

/// What one flight is flown with: `sitl`'s flight flags.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlightInputs {
    pub scenario: Option<String>,
    pub mission: Option<String>,
    pub world: Option<String>,
    pub explore: bool,
    pub vehicle: String,
    pub controller: Option<String>,
    pub state_source: Option<String>,
    pub gps: String,
    pub camera: Option<String>,
    pub home: Option<String>,
    pub wind: String,
    pub seed: u64,
    pub fault: Vec<String>,
    /// `sitl --param`s (absent when none, so that a flight's id is what it was before the key).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub param: Vec<String>,
    pub timeout: Option<f64>,
    pub speed: String,
    /// The random draw's number at this grid point (`null` without draws).
    pub draw: Option<usize>,
    /// Vehicles in the flight (`sitl --instances`); absent for one (and then left out of the
    /// id's text, so a one-vehicle flight's id is what it was before the key existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instances: Option<u8>,
}

impl FlightInputs {
    /// The flight's id: 12 hex digits of a hash of its inputs.
    pub fn id(&self) -> String {
        let text = serde_json::to_string(self).expect("inputs serialize");
        format!("{:012x}", fnv1a(text.as_bytes()) >> 16)
    }

    /// The grid point's key for its random draws: the id of its inputs with the mission and
    /// world files by name only, so that a clone of the repository elsewhere (another user's
    /// checkout, a CI runner's temporary directory) draws the same winds for the same spec.
    pub fn draw_key(&self) -> String {
        let by_name = |p: &Option<String>| {
            p.as_ref().map(|p| {
                Path::new(p)
                    .file_name()
                    .map_or(p.clone(), |n| n.to_string_lossy().into_owned())
            })
        };
        let mut f = self.clone();
        f.mission = by_name(&f.mission);
        f.world = by_name(&f.world);
        f.id()
    }

    /// A short description for progress lines and the report.
    pub fn label(&self) -> String {
        let mut parts = vec![];
        if let Some(s) = &self.scenario {
            parts.push(s.clone());
        }
        for p in [&self.mission, &self.world].into_iter().flatten() {
            parts.push(
                Path::new(p)
                    .file_name()
                    .map_or(p.clone(), |n| n.to_string_lossy().into_owned()),
            );
        }
        if self.explore {
            parts.push("explore".into());
        }
        parts.push(self.vehicle.clone());
        for v in [&self.controller, &self.state_source].into_iter().flatten() {
            parts.push(v.clone());
        }
        if self.gps != "on" {
            parts.push(format!("gps {}", self.gps));
        }
        parts.push(format!("seed {}", self.seed));
        if self.wind != "0" {
            parts.push(format!("wind {}", self.wind));
        }
        if !self.fault.is_empty() {
            parts.push(format!("fault {}", self.fault.join(",")));
        }
        if let Some(n) = self.instances {
            parts.push(format!("{n} vehicles"));
        }
        parts.join(", ")
    }

    /// The `sitl` arguments that fly it (without the campaign's own output flags).
    pub fn sitl_args(&self) -> Vec<String> {
        let mut a: Vec<String> = vec![];
        let mut push = |k: &str, v: &str| {
            a.push(k.into());
            a.push(v.into());
        };
        if let Some(s) = &self.scenario {
            push("--scenario", s);
        }
        if let Some(m) = &self.mission {
            push("--mission", m);
        }
        if let Some(w) = &self.world {
            push("--world", w);
        }
        push("--vehicle", &self.vehicle);
        if let Some(c) = &self.controller {
            push("--controller", c);
        }
        if let Some(s) = &self.state_source {
            push("--state-source", s);
        }
        push("--gps", &self.gps);
        if let Some(c) = &self.camera {
            push("--camera", c);
        }
        if let Some(h) = &self.home {
            push("--home", h);
        }
        push("--wind", &self.wind);
        push("--seed", &self.seed.to_string());
        for f in &self.fault {
            push("--fault", f);
        }
        for p in &self.param {
            push("--param", p);
        }
        if let Some(t) = self.timeout {
            push("--timeout", &t.to_string());
        }
        push("--speed", &self.speed);
        if self.explore {
            a.push("--explore".into());
        }
        if let Some(n) = self.instances {
            push_instances(&mut a, n);
        }
        a
    }
}

fn push_instances(a: &mut Vec<String>, n: u8) {
    a.push("--instances".into());
    a.push(n.to_string());
}

/// FNV-1a, 64 bits: a stable hash for ids (the standard library's is not stable across
/// releases).
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// A flight of the campaign: its place in the spec's order, id and inputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Flight {
    pub index: usize,
    pub id: String,
    pub label: String,
    pub inputs: FlightInputs,
}

fn path_text(p: &Path, what: &str) -> Result<String> {
    if !p.is_file() {
        bail!("{what} {}: no such file", p.display());
    }
    let abs = std::fs::canonicalize(p).with_context(|| format!("{what} {}", p.display()))?;
    Ok(abs.display().to_string())
}

fn nonempty<T>(v: Vec<T>, what: &str) -> Result<Vec<T>> {
    if v.is_empty() {
        bail!("{what}: an empty list (give at least one value, or leave the key out)");
    }
    Ok(v)
}

/// Checks one flight's values as `sitl` would, before anything flies, so a typo in the 500th
/// combination does not surface after 499 flights.
fn check(inputs: &FlightInputs, checked: &mut BTreeMap<String, ()>) -> Result<()> {
    let mut once = |key: String, f: &dyn Fn() -> Result<()>| -> Result<()> {
        if checked.contains_key(&key) {
            return Ok(());
        }
        f()?;
        checked.insert(key, ());
        Ok(())
    };
    once(format!("vehicle {}", inputs.vehicle), &|| {
        link::airframe::VehicleDoc::load(&inputs.vehicle)
            .map(|_| ())
            .map_err(|e| anyhow!("vehicle {:?}: {e}", inputs.vehicle))
    })?;
    if let Some(s) = &inputs.scenario {
        once(format!("scenario {s}"), &|| {
            missions::scenario::Scenario::builtin(s)
                .map(|_| ())
                .map_err(|e| anyhow!("scenario {s:?}: {e}"))
        })?;
    }
    once(format!("wind {}", inputs.wind), &|| {
        simulator::params::Wind::parse(&inputs.wind)
            .map(|_| ())
            .map_err(|e| anyhow!("wind {:?}: {e}", inputs.wind))
    })?;
    for f in &inputs.fault {
        once(format!("fault {f}"), &|| {
            link::failure::Failure::parse_timed(f)
                .map(|_| ())
                .map_err(|e| anyhow!("fault {f:?}: {e}"))
        })?;
    }
    for p in &inputs.param {
        once(format!("param {p} on {}", inputs.vehicle), &|| {
            let (name, value) = p
                .split_once('=')
                .ok_or_else(|| anyhow!("param {p:?}: expected NAME=VALUE"))?;
            let v: f32 = value
                .trim()
                .parse()
                .map_err(|_| anyhow!("param {p:?}: the value is not a number"))?;
            let doc = link::airframe::VehicleDoc::load(&inputs.vehicle)?;
            let mut ap = autopilot::Autopilot::new(&doc, None, None, None, None)?;
            ap.set_param(name.trim(), v)
                .map(|_| ())
                .map_err(|e| anyhow!("param {p:?}: {e}"))
        })?;
    }
    once(format!("speed {}", inputs.speed), &|| {
        simulator::node::Speed::parse(&inputs.speed)
            .map(|_| ())
            .map_err(|e| anyhow!("speed {:?}: {e}", inputs.speed))
    })?;
    if let Some(h) = &inputs.home {
        once(format!("home {h}"), &|| {
            link::geo::Geodetic::parse(h)
                .map(|_| ())
                .map_err(|e| anyhow!("home {h:?}: {e}"))
        })?;
    }
    if let Some(w) = &inputs.world {
        once(format!("world {w}"), &|| {
            missions::world::World::load(Path::new(w))
                .map(|_| ())
                .map_err(|e| anyhow!("world {w}: {e}"))
        })?;
    }
    if let Some(m) = &inputs.mission {
        once(format!("mission {m}"), &|| {
            crate::mission_client::load_plan(Path::new(m))
                .map(|_| ())
                .map_err(|e| anyhow!("mission {m}: {e:#}"))
        })?;
    }
    if inputs.gps != "on" && inputs.gps != "off" {
        bail!("gps {:?}: expected on or off", inputs.gps);
    }
    if let Some(c) = &inputs.camera {
        if c != "on" && c != "off" {
            bail!("camera {c:?}: expected on or off");
        }
    }
    if let Some(t) = inputs.timeout {
        if !(t.is_finite() && t > 0.0) {
            bail!("timeout {t}: must be a positive number of seconds");
        }
    }
    if let Some(n) = inputs.instances {
        if !(1..=16).contains(&n) {
            bail!("instances {n}: 1 to 16 vehicles");
        }
    }
    if inputs.explore && inputs.world.is_none() {
        bail!("explore: needs a world");
    }
    if inputs.scenario.is_some() && (inputs.mission.is_some() || inputs.world.is_some()) {
        bail!(
            "scenario {:?}: not with a mission or a world (as sitl)",
            inputs.scenario
        );
    }
    if inputs.scenario.is_none() && inputs.mission.is_none() && inputs.world.is_none() {
        bail!("nothing to fly: give a scenario, a mission or a world");
    }
    if inputs.scenario.as_deref() == Some("qball-paper") {
        bail!("scenario \"qball-paper\": a replay of seed 1's figures, not a flight to campaign");
    }
    Ok(())
}

/// A uniform draw in `[lo, hi]`, rounded to `digits` decimals so that the flight's inputs read
/// as they fly.
fn draw(rng: &mut link::rng::Rng, [lo, hi]: [f64; 2], digits: i32, what: &str) -> Result<f64> {
    if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
        bail!("random.{what} [{lo}, {hi}]: expected [LO, HI] with LO <= HI");
    }
    let k = 10f64.powi(digits);
    Ok(((lo + (hi - lo) * rng.uniform()) * k).round() / k)
}

fn pick<T: Clone>(rng: &mut link::rng::Rng, v: &[T], what: &str) -> Result<T> {
    if v.is_empty() {
        bail!("random.{what}: an empty list of choices");
    }
    let i = ((rng.uniform() * v.len() as f64) as usize).min(v.len() - 1);
    Ok(v[i].clone())
}

/// Every flight of the spec, in the spec's order (seeds innermost, then draws), each checked.
pub fn expand(spec: &Spec) -> Result<Vec<Flight>> {
    let strings = |v: &Option<OneOrMany<String>>, what: &str| -> Result<Vec<Option<String>>> {
        match v {
            None => Ok(vec![None]),
            Some(v) => Ok(nonempty(v.values(), what)?.into_iter().map(Some).collect()),
        }
    };
    let paths = |v: &Option<OneOrMany<PathBuf>>, what: &str| -> Result<Vec<Option<String>>> {
        match v {
            None => Ok(vec![None]),
            Some(v) => nonempty(v.values(), what)?
                .iter()
                .map(|p| path_text(p, what).map(Some))
                .collect(),
        }
    };
    let scenarios = strings(&spec.scenario, "scenario")?;
    let missions = paths(&spec.mission, "mission")?;
    let worlds = paths(&spec.world, "world")?;
    let vehicles = strings(&spec.vehicle, "vehicle")?;
    let controllers = strings(&spec.controller, "controller")?;
    let sources = strings(&spec.state_source, "state_source")?;
    let gps = strings(&spec.gps, "gps")?;
    let homes = strings(&spec.home, "home")?;
    let winds = strings(&spec.wind, "wind")?;
    let fault_sets = match &spec.faults {
        None => vec![vec![]],
        Some(v) => nonempty(v.clone(), "faults")?,
    };
    let seeds = match &spec.seeds {
        None => vec![1],
        Some(s) => s.values()?,
    };
    let instance_counts: Vec<Option<u8>> = match &spec.instances {
        None => vec![None],
        // One vehicle is the plain flight (the same id as without the key).
        Some(v) => nonempty(v.values(), "instances")?
            .into_iter()
            .map(|n| (n != 1).then_some(n))
            .collect(),
    };
    let random = spec.random.clone();
    let draws = random.as_ref().map(|r| r.draws.unwrap_or(1));
    if draws == Some(0) {
        bail!("random.draws: 0 (at least 1)");
    }
    let random_paths = |v: &Option<Vec<PathBuf>>, what: &str| -> Result<Option<Vec<String>>> {
        v.as_ref()
            .map(|v| v.iter().map(|p| path_text(p, what)).collect())
            .transpose()
    };
    let r_missions = random_paths(
        &random.as_ref().and_then(|r| r.mission.clone()),
        "random.mission",
    )?;
    let r_worlds = random_paths(
        &random.as_ref().and_then(|r| r.world.clone()),
        "random.world",
    )?;
    let speed = spec.speed.clone().unwrap_or_else(|| "max".into());
    let mut out = vec![];
    let mut checked = BTreeMap::new();
    let mut seen = BTreeMap::new();
    for scenario in &scenarios {
        for mission in &missions {
            for world in &worlds {
                for vehicle in &vehicles {
                    for controller in &controllers {
                        for source in &sources {
                            for g in &gps {
                                for home in &homes {
                                    for wind in &winds {
                                        for faults in &fault_sets {
                                            for &instances in &instance_counts {
                                                for &seed in &seeds {
                                                    let base = FlightInputs {
                                                        scenario: scenario.clone(),
                                                        mission: mission.clone(),
                                                        world: world.clone(),
                                                        explore: spec.explore.unwrap_or(false),
                                                        vehicle: vehicle
                                                            .clone()
                                                            .unwrap_or_else(|| "x500".into()),
                                                        controller: controller.clone(),
                                                        state_source: source.clone(),
                                                        gps: g
                                                            .clone()
                                                            .unwrap_or_else(|| "on".into()),
                                                        camera: spec.camera.clone(),
                                                        home: home.clone(),
                                                        wind: wind
                                                            .clone()
                                                            .unwrap_or_else(|| "0".into()),
                                                        seed,
                                                        fault: spec
                                                            .fault
                                                            .iter()
                                                            .flatten()
                                                            .chain(faults)
                                                            .cloned()
                                                            .collect(),
                                                        param: spec
                                                            .param
                                                            .clone()
                                                            .unwrap_or_default(),
                                                        timeout: spec.timeout,
                                                        speed: speed.clone(),
                                                        draw: None,
                                                        instances,
                                                    };
                                                    let flights = match (&random, draws) {
                                                        (Some(r), Some(n)) => (0..n)
                                                            .map(|k| {
                                                                drawn(
                                                                    &base,
                                                                    r,
                                                                    k,
                                                                    &r_missions,
                                                                    &r_worlds,
                                                                )
                                                            })
                                                            .collect::<Result<Vec<_>>>()?,
                                                        _ => vec![base],
                                                    };
                                                    for inputs in flights {
                                                        check(&inputs, &mut checked).map_err(
                                                            |e| {
                                                                anyhow!(
                                                            "campaign flight {} ({}): {e:#}",
                                                            out.len() + 1,
                                                            inputs.label()
                                                        )
                                                            },
                                                        )?;
                                                        let id = inputs.id();
                                                        if let Some(first) =
                                                            seen.insert(id.clone(), out.len())
                                                        {
                                                            bail!(
                                                            "campaign flights {} and {} are the same flight ({}): a grid axis lists a value twice",
                                                            first + 1,
                                                            out.len() + 1,
                                                            inputs.label()
                                                        );
                                                        }
                                                        out.push(Flight {
                                                            index: out.len(),
                                                            id,
                                                            label: inputs.label(),
                                                            inputs,
                                                        });
                                                    }
                                                }
                                            }
                                        }
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    Ok(out)
}

/// Draw `k` at the grid point `base`: its RNG is seeded by the draw seed, the grid point's
/// [`FlightInputs::draw_key`] and `k`, so a flight's draw does not depend on what else the
/// spec holds, nor on where its files are.
fn drawn(
    base: &FlightInputs,
    r: &Random,
    k: usize,
    missions: &Option<Vec<String>>,
    worlds: &Option<Vec<String>>,
) -> Result<FlightInputs> {
    let salt = fnv1a(format!("{}:{}:{k}", r.seed.unwrap_or(1), base.draw_key()).as_bytes());
    let mut rng = link::rng::Rng::new(salt);
    let mut f = base.clone();
    f.draw = Some(k);
    if let Some(s) = r.wind_speed {
        let speed = draw(&mut rng, s, 2, "wind_speed")?;
        let from = draw(
            &mut rng,
            r.wind_from.unwrap_or([0.0, 360.0]),
            1,
            "wind_from",
        )?;
        let gust = match r.gust_sigma {
            Some(g) => draw(&mut rng, g, 2, "gust_sigma")?,
            None => 0.0,
        };
        if speed < 0.0 || gust < 0.0 {
            bail!("random: a negative wind speed or gust sigma");
        }
        f.wind = format!("{speed}:{from}:{gust}");
    } else if r.wind_from.is_some() || r.gust_sigma.is_some() {
        bail!("random.wind_from / random.gust_sigma: need random.wind_speed as well");
    }
    if let Some(v) = &r.vehicle {
        f.vehicle = pick(&mut rng, v, "vehicle")?;
    }
    if let Some(v) = missions {
        f.mission = Some(pick(&mut rng, v, "mission")?);
    }
    if let Some(v) = worlds {
        f.world = Some(pick(&mut rng, v, "world")?);
    }
    if let Some(v) = &r.controller {
        f.controller = Some(pick(&mut rng, v, "controller")?);
    }
    if let Some(v) = &r.state_source {
        f.state_source = Some(pick(&mut rng, v, "state_source")?);
    }
    if let Some(v) = &r.faults {
        f.fault.extend(pick(&mut rng, v, "faults")?);
    }
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_parse_ranges_lists_and_refuse_nonsense() {
        assert_eq!(parse_seeds("1..3").unwrap(), vec![1, 2, 3]);
        assert_eq!(parse_seeds("1..=2, 7").unwrap(), vec![1, 2, 7]);
        assert!(parse_seeds("5..1").is_err());
        assert!(parse_seeds("a..3")
            .unwrap_err()
            .to_string()
            .contains("\"a\""));
    }

    fn hover() -> Spec {
        Spec {
            scenario: Some(OneOrMany::One("hover".into())),
            ..Spec::default()
        }
    }

    #[test]
    fn a_grid_flies_every_combination_with_seeds_innermost() {
        let spec = Spec {
            vehicle: Some(OneOrMany::Many(vec!["x500".into(), "crazyflie".into()])),
            wind: Some(OneOrMany::Many(vec!["0".into(), "3:90".into()])),
            seeds: Some(Seeds::Text("1..3".into())),
            ..hover()
        };
        let f = expand(&spec).unwrap();
        assert_eq!(f.len(), 12);
        assert_eq!(
            f.iter().take(3).map(|f| f.inputs.seed).collect::<Vec<_>>(),
            vec![1, 2, 3]
        );
        assert_eq!(f[3].inputs.wind, "3:90");
        assert_eq!(f[6].inputs.vehicle, "crazyflie");
        let ids: std::collections::BTreeSet<_> = f.iter().map(|f| f.id.clone()).collect();
        assert_eq!(ids.len(), 12);
    }

    #[test]
    fn one_vehicle_is_the_plain_flight_and_more_fly_with_instances() {
        let plain = expand(&hover()).unwrap();
        let both = expand(&Spec {
            instances: Some(OneOrMany::Many(vec![1, 2])),
            ..hover()
        })
        .unwrap();
        assert_eq!(both.len(), 2);
        assert_eq!(both[0].id, plain[0].id);
        assert_eq!(both[1].inputs.instances, Some(2));
        assert!(both[1]
            .inputs
            .sitl_args()
            .windows(2)
            .any(|w| w == ["--instances", "2"]));
        assert!(expand(&Spec {
            instances: Some(OneOrMany::One(17)),
            ..hover()
        })
        .is_err());
    }

    /// Found by the README's campaign recipe on clean clones: the draws were salted with the
    /// id, which holds the mission's resolved path, so every checkout (a CI runner's
    /// temporary directory) drew other winds and the same spec flew other flights.
    #[test]
    fn a_draw_does_not_depend_on_where_the_files_are() {
        let r = Random {
            wind_speed: Some([0.0, 8.0]),
            ..Random::default()
        };
        let at = |dir: &str| FlightInputs {
            mission: Some(format!("{dir}/missions/examples/square-20m.plan")),
            ..expand(&hover()).unwrap()[0].inputs.clone()
        };
        let here = drawn(&at("/work/main"), &r, 0, &None, &None).unwrap();
        let there = drawn(&at("/tmp/tmp.Xy12"), &r, 0, &None, &None).unwrap();
        assert_eq!(here.wind, there.wind);
        assert_ne!(
            here.id(),
            there.id(),
            "the ids (result files) stay per checkout"
        );
        let other = FlightInputs {
            mission: Some("/work/main/missions/examples/default.plan".into()),
            ..at("/work/main")
        };
        assert_ne!(drawn(&other, &r, 0, &None, &None).unwrap().wind, here.wind);
    }

    #[test]
    fn a_flights_id_and_draw_do_not_depend_on_the_rest_of_the_spec() {
        let r = Random {
            draws: Some(2),
            wind_speed: Some([0.0, 8.0]),
            gust_sigma: Some([0.0, 2.0]),
            ..Random::default()
        };
        let small = expand(&Spec {
            seeds: Some(Seeds::Text("1..2".into())),
            random: Some(r.clone()),
            ..hover()
        })
        .unwrap();
        let big = expand(&Spec {
            seeds: Some(Seeds::Text("1..5".into())),
            random: Some(r),
            ..hover()
        })
        .unwrap();
        assert_eq!(small.len(), 4);
        assert_eq!(big.len(), 10);
        for f in &small {
            let same = big.iter().find(|g| g.id == f.id).expect("same flight");
            assert_eq!(same.inputs, f.inputs);
        }
        // The two draws of one grid point differ.
        assert_ne!(small[0].inputs.wind, small[1].inputs.wind);
        let w = simulator::params::Wind::parse(&small[0].inputs.wind).unwrap();
        assert!((0.0..=8.0).contains(&w.speed_mps));
    }

    #[test]
    fn a_bad_value_is_named_before_anything_flies() {
        let spec = Spec {
            vehicle: Some(OneOrMany::Many(vec!["x500".into(), "x600".into()])),
            ..hover()
        };
        let e = format!("{:#}", expand(&spec).unwrap_err());
        assert!(e.contains("x600"), "{e}");
        let spec = Spec {
            wind: Some(OneOrMany::One("fast".into())),
            ..hover()
        };
        assert!(format!("{:#}", expand(&spec).unwrap_err()).contains("wind \"fast\""));
        let spec = Spec {
            seeds: Some(Seeds::Many(vec![1, 1])),
            ..hover()
        };
        assert!(format!("{:#}", expand(&spec).unwrap_err()).contains("same flight"));
        assert!(expand(&Spec::default()).is_err());
        for (param, says) in [
            ("NAV_DLL_ACT=7", "NAV_DLL_ACT"),
            ("NO_SUCH_PARAM=1", "NO_SUCH_PARAM"),
            ("NAV_DLL_ACT", "NAME=VALUE"),
            ("NAV_DLL_ACT=two", "not a number"),
        ] {
            let spec = Spec {
                param: Some(vec![param.into()]),
                ..hover()
            };
            let e = format!("{:#}", expand(&spec).unwrap_err());
            assert!(e.contains(says), "{param}: {e}");
        }
        let spec = Spec {
            fault: Some(vec!["mavlink-stuck@3".into()]),
            ..hover()
        };
        assert!(format!("{:#}", expand(&spec).unwrap_err()).contains("mavlink-stuck"));
    }

    #[test]
    fn parameters_reach_every_flight_and_leave_the_plain_ids_alone() {
        let plain = expand(&hover()).unwrap();
        let with = expand(&Spec {
            param: Some(vec!["NAV_DLL_ACT=2".into()]),
            fault: Some(vec!["mavlink-off@5".into()]),
            ..hover()
        })
        .unwrap();
        assert!(with[0]
            .inputs
            .sitl_args()
            .windows(2)
            .any(|w| w == ["--param", "NAV_DLL_ACT=2"]));
        assert_ne!(with[0].id, plain[0].id);
        assert!(!serde_json::to_string(&plain[0].inputs)
            .unwrap()
            .contains("param"));
    }

    #[test]
    fn a_spec_file_reads_as_toml_with_paths_from_its_directory() {
        let dir = std::env::temp_dir().join(format!("campaign-spec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("m.plan"), "x").unwrap();
        std::fs::write(
            dir.join("c.toml"),
            "name = \"t\"\nmission = \"m.plan\"\nseeds = \"1..2\"\nwind = [\"0\", \"5:270:1\"]\n[random]\ndraws = 3\n",
        )
        .unwrap();
        let s = Spec::load(&dir.join("c.toml")).unwrap();
        assert_eq!(s.mission, Some(OneOrMany::One(dir.join("m.plan"))));
        assert_eq!(s.random.as_ref().unwrap().draws, Some(3));
        std::fs::write(dir.join("bad.toml"), "vehicles = \"x500\"\n").unwrap();
        let e = Spec::load(&dir.join("bad.toml")).unwrap_err().to_string();
        assert!(e.contains("vehicles"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
