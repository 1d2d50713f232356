//! Component metadata, as PX4 serves it: COMPONENT_METADATA (397, on REQUEST_MESSAGE) names a
//! general metadata file on MAVLink FTP, which names the parameter metadata file; both are
//! generated at start from the parameter table and served, read-only, under `/meta`.
//!
//! What the clients need (MAVSDK's `mavlink_component_metadata.cpp`, QGC's
//! `ComponentInformation`): `"version": 1` in both files, each `metadataTypes` entry with its
//! `type`, `uri` and `fileCrc` (QGC skips one without a CRC), plain JSON (`.xz` is optional).
//! The CRCs are MAVLink FTP's (PX4's crc32part) and are used by both clients as cache keys only:
//! a changed file must change its CRC, which it does, since the CRC is over the bytes served.

use link::common::COMPONENT_METADATA_DATA;

use super::ftp::crc32;
use super::MavMessage;

/// Where the general metadata file is, as COMPONENT_METADATA's URI and as an FTP path.
pub const GENERAL_URI: &str = "mftp://meta/general.json";
pub const GENERAL_PATH: &str = "meta/general.json";
/// The parameter metadata file.
pub const PARAMETERS_URI: &str = "mftp://meta/parameters.json";
pub const PARAMETERS_PATH: &str = "meta/parameters.json";
/// COMP_METADATA_TYPE_PARAMETER.
const TYPE_PARAMETER: u32 = 1;

/// The metadata files and the general file's CRC.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ComponentMetadata {
    general: Vec<u8>,
    parameters: Vec<u8>,
    general_crc: u32,
}

impl ComponentMetadata {
    /// The files for this parameter metadata (PX4's `parameters.json`, version 1).
    pub fn new(parameters: Vec<u8>) -> Self {
        let general = serde_json::json!({
            "version": 1,
            "vendorName": "sitl-autopilot",
            "modelName": "SITL quadrotor",
            "firmwareVersion": env!("CARGO_PKG_VERSION"),
            "metadataTypes": [{
                "type": TYPE_PARAMETER,
                "uri": PARAMETERS_URI,
                "fileCrc": crc32(&parameters),
            }],
        });
        let general = serde_json::to_vec_pretty(&general).expect("metadata serializes");
        Self {
            general_crc: crc32(&general),
            general,
            parameters,
        }
    }

    /// The answer to REQUEST_MESSAGE(COMPONENT_METADATA).
    pub fn message(&self, time_boot_ms: u32) -> MavMessage {
        let mut uri = [0u8; 100];
        uri[..GENERAL_URI.len()].copy_from_slice(GENERAL_URI.as_bytes());
        MavMessage::COMPONENT_METADATA(COMPONENT_METADATA_DATA {
            time_boot_ms,
            file_crc: self.general_crc,
            uri: uri.into(),
        })
    }

    /// The file at an FTP path under `/meta` (with or without the leading '/').
    pub fn file(&self, path: &str) -> Option<&[u8]> {
        match path.trim_start_matches('/') {
            GENERAL_PATH => Some(&self.general),
            PARAMETERS_PATH => Some(&self.parameters),
            _ => None,
        }
    }

    /// `/meta`'s files: (name, size).
    pub fn listing(&self) -> [(&'static str, usize); 2] {
        [
            ("general.json", self.general.len()),
            ("parameters.json", self.parameters.len()),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_general_file_names_the_parameter_file_with_its_crc_and_the_message_names_it() {
        let params = br#"{"version":1,"parameters":[]}"#.to_vec();
        let m = ComponentMetadata::new(params.clone());
        let general: serde_json::Value =
            serde_json::from_slice(m.file("/meta/general.json").unwrap())
                .expect("general.json is JSON");
        assert_eq!(general["version"], 1);
        let entry = &general["metadataTypes"][0];
        assert_eq!(entry["type"], 1);
        assert_eq!(entry["uri"], PARAMETERS_URI);
        assert_eq!(entry["fileCrc"], crc32(&params));
        assert_eq!(m.file("meta/parameters.json"), Some(&params[..]));
        assert_eq!(m.file("meta/other.json"), None);
        let MavMessage::COMPONENT_METADATA(c) = m.message(1234) else {
            panic!("COMPONENT_METADATA");
        };
        assert_eq!(c.file_crc, crc32(m.file(GENERAL_PATH).unwrap()));
        assert!(c.uri.starts_with(GENERAL_URI.as_bytes()) && c.uri[GENERAL_URI.len()] == 0);
    }
}
