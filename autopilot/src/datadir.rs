//! The autopilot's data directory: the stored plan (mission, fence, rally as a QGC `.plan`
//! file) and the parameters changed from their defaults (`params.json`), so that a restart
//! keeps both. Writes are atomic (temporary file, then rename): a crash never leaves half a
//! file. A file that cannot be read is reported and set aside, never overwritten silently.

use std::path::{Path, PathBuf};

use missions::item::Plan;

use crate::params::SavedParams;

pub const PLAN_FILE: &str = "plan.plan";
pub const PARAMS_FILE: &str = "params.json";
/// The MAVLink 2 signing key: 64 hex digits, mode 0600 (SETUP_SIGNING writes it; a user may).
pub const SIGNING_KEY_FILE: &str = "signing.key";

#[derive(Debug, Clone)]
pub struct DataDir {
    dir: PathBuf,
}

/// The default: `$XDG_STATE_HOME/sitl-autopilot/VEHICLE`, else
/// `~/.local/state/sitl-autopilot/VEHICLE`, else `./sitl-autopilot-state/VEHICLE`.
pub fn default_dir(vehicle: &str) -> PathBuf {
    let name = Path::new(vehicle)
        .file_stem()
        .map_or_else(|| vehicle.to_string(), |s| s.to_string_lossy().into_owned());
    let base = std::env::var_os("XDG_STATE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".local/state")))
        .map_or_else(
            || PathBuf::from("sitl-autopilot-state"),
            |b| b.join("sitl-autopilot"),
        );
    base.join(name)
}

impl DataDir {
    pub fn open(dir: &Path) -> Result<Self, String> {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create data directory {}: {e}", dir.display()))?;
        Ok(Self {
            dir: dir.to_path_buf(),
        })
    }

    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// Moves an unreadable file aside (`NAME.bad`) so that the next save does not destroy it.
    fn set_aside(&self, name: &str) -> String {
        let from = self.dir.join(name);
        let to = self.dir.join(format!("{name}.bad"));
        match std::fs::rename(&from, &to) {
            Ok(()) => format!("kept as {}", to.display()),
            Err(e) => format!("could not move it aside: {e}"),
        }
    }

    /// The stored plan; `Ok(None)` when there is none. On a bad file: an error naming it (and
    /// the file is set aside).
    pub fn load_plan(&self) -> Result<Option<Plan>, String> {
        let p = self.dir.join(PLAN_FILE);
        let text = match std::fs::read_to_string(&p) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(format!("cannot read {}: {e}", p.display())),
        };
        missions::plan::parse_plan(&text).map(Some).map_err(|e| {
            let aside = self.set_aside(PLAN_FILE);
            format!("stored plan {} is invalid ({e}); {aside}", p.display())
        })
    }

    /// Saves the plan; `home` fills the `.plan` file's planned home when the plan has none
    /// (uploads over MAVLink carry no home).
    pub fn save_plan(&self, plan: &Plan, home: Option<link::geo::Geodetic>) -> Result<(), String> {
        let mut plan = plan.clone();
        if plan.planned_home.is_none() {
            plan.planned_home = Some(home.unwrap_or(link::geo::Geodetic {
                lat_deg: 0.0,
                lon_deg: 0.0,
                alt_amsl_m: 0.0,
            }));
        }
        let text = missions::plan::write_plan(&plan)
            .map_err(|e| format!("cannot encode the plan: {e}"))?;
        self.write_atomic(PLAN_FILE, text.as_bytes())
    }

    pub fn load_params(&self) -> Result<SavedParams, String> {
        let p = self.dir.join(PARAMS_FILE);
        let text = match std::fs::read_to_string(&p) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(SavedParams::new()),
            Err(e) => return Err(format!("cannot read {}: {e}", p.display())),
        };
        serde_json::from_str(&text).map_err(|e| {
            let aside = self.set_aside(PARAMS_FILE);
            format!(
                "stored parameters {} are invalid ({e}); {aside}",
                p.display()
            )
        })
    }

    pub fn save_params(&self, saved: &SavedParams) -> Result<(), String> {
        let text = serde_json::to_string_pretty(saved).expect("parameters serialize");
        self.write_atomic(PARAMS_FILE, text.as_bytes())
    }

    /// The stored signing key (`None`: none stored). A file that is not 64 hex digits is an
    /// error naming it (and left where it is: the vehicle then runs unsigned, and says so).
    pub fn load_signing_key(&self) -> Result<Option<[u8; 32]>, String> {
        let p = self.dir.join(SIGNING_KEY_FILE);
        let text = match std::fs::read_to_string(&p) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(format!("cannot read {}: {e}", p.display())),
        };
        link::signing::parse_key_hex(&text)
            .map(Some)
            .ok_or_else(|| {
                format!(
                    "{} is not a signing key (64 hex digits); signing is off until it is",
                    p.display()
                )
            })
    }

    /// Stores the signing key, readable by the owner only; `None` removes it.
    pub fn save_signing_key(&self, key: Option<&[u8; 32]>) -> Result<(), String> {
        let Some(key) = key else {
            let p = self.dir.join(SIGNING_KEY_FILE);
            return match std::fs::remove_file(&p) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    Err(format!("cannot remove {}: {e}", p.display()))
                }
                _ => Ok(()),
            };
        };
        let text = format!("{}\n", link::signing::key_hex(key));
        self.write_atomic_mode(SIGNING_KEY_FILE, text.as_bytes(), Some(0o600))
    }

    fn write_atomic(&self, name: &str, bytes: &[u8]) -> Result<(), String> {
        self.write_atomic_mode(name, bytes, None)
    }

    fn write_atomic_mode(&self, name: &str, bytes: &[u8], mode: Option<u32>) -> Result<(), String> {
        use std::io::Write;
        use std::os::unix::fs::OpenOptionsExt;
        let tmp = self.dir.join(format!(".{name}.tmp"));
        let dst = self.dir.join(name);
        let _ = std::fs::remove_file(&tmp);
        let mut open = std::fs::OpenOptions::new();
        open.write(true).create_new(true);
        if let Some(m) = mode {
            // Created with it: never readable by others, not even between create and chmod.
            open.mode(m);
        }
        open.open(&tmp)
            .and_then(|mut f| f.write_all(bytes))
            .and_then(|()| std::fs::rename(&tmp, &dst))
            .map_err(|e| format!("cannot write {}: {e}", dst.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("datadir-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn plan_and_params_round_trip() {
        let d = DataDir::open(&tmp("rt")).unwrap();
        assert_eq!(d.load_plan().unwrap(), None);
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../missions/examples/with-fence.plan"
        ))
        .unwrap();
        let plan = missions::plan::parse_plan(&text).unwrap();
        d.save_plan(&plan, None).unwrap();
        let back = d.load_plan().unwrap().unwrap();
        assert_eq!(back.mission, plan.mission);
        assert_eq!(back.fence, plan.fence);
        let mut saved = SavedParams::new();
        saved.insert("MPC_XY_CRUISE".into(), 3.5);
        d.save_params(&saved).unwrap();
        assert_eq!(d.load_params().unwrap(), saved);
    }

    #[test]
    fn the_signing_key_is_stored_for_the_owner_only() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tmp("key");
        let d = DataDir::open(&dir).unwrap();
        assert_eq!(d.load_signing_key().unwrap(), None);
        let key = [0xA5; 32];
        d.save_signing_key(Some(&key)).unwrap();
        assert_eq!(d.load_signing_key().unwrap(), Some(key));
        let mode = std::fs::metadata(dir.join(SIGNING_KEY_FILE))
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o600);
        std::fs::write(dir.join(SIGNING_KEY_FILE), "not a key").unwrap();
        let e = d.load_signing_key().unwrap_err();
        assert!(e.contains("signing.key") && e.contains("64 hex"), "{e}");
        d.save_signing_key(None).unwrap();
        assert_eq!(d.load_signing_key().unwrap(), None);
    }

    #[test]
    fn a_corrupt_plan_is_reported_and_set_aside_not_lost() {
        let dir = tmp("bad");
        let d = DataDir::open(&dir).unwrap();
        std::fs::write(dir.join(PLAN_FILE), "{ not json").unwrap();
        let e = d.load_plan().unwrap_err();
        assert!(e.contains("plan.plan") && e.contains("invalid"), "{e}");
        assert_eq!(
            std::fs::read_to_string(dir.join("plan.plan.bad")).unwrap(),
            "{ not json"
        );
        assert_eq!(d.load_plan().unwrap(), None);
    }
}
