//! The mission microservice (mission, fence and rally lists): upload with per-item requests,
//! retries and timeouts; download answering any request in any order; clear.
//!
//! A list is replaced only when its last item has arrived and the whole list validates; an
//! upload that is rejected, cancelled or times out leaves the stored plan exactly as it was.
//! Items are converted as they arrive, so an unsupported command or a bad coordinate ends the
//! upload at that item with the MAV_MISSION result and a text naming the item.

// Legacy messages (SET_MODE, MISSION_ITEM, MISSION_REQUEST, PING ...) are served on purpose:
// pymavlink scripts, MAVProxy and QGC still send them.
#![allow(deprecated)]

use std::collections::HashMap;
use std::time::Duration;

use link::codec::Frame;
use link::common::*;
use link::mavlink::MessageData;
use link::MavMessage;
use missions::item::{FenceItem, MissionItem, MissionType, Plan, PlanList, RallyPoint};
use missions::validate::{check_capacity, ItemError};
use missions::wire::{ItemFields, PlanItem, RawMissionItem};

use super::{for_us, LinkId};

/// Largest list sizes (MISSION_COUNT above these gets NO_SPACE).
pub const MISSION_CAPACITY: usize = 2000;
pub const FENCE_CAPACITY: usize = 256;
pub const RALLY_CAPACITY: usize = 64;
/// Re-request an item after this long without it (the spec's item timeout).
const ITEM_TIMEOUT: Duration = Duration::from_millis(250);
/// Give up after this many re-requests of the same item.
const MAX_RETRIES: u32 = 8;

/// What the service wants done. Short-lived and few per call: size is not a concern.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Note {
    Send(LinkId, MavMessage),
    /// A list of this type was replaced by a complete, valid upload.
    Accepted(MissionType),
    /// These lists were cleared.
    Cleared(Vec<MissionType>),
    /// An upload was refused (text names the item and the reason).
    Rejected(String),
    /// An upload was abandoned by the client.
    TimedOut(String),
}

#[derive(Debug, Clone)]
struct Upload {
    kind: MissionType,
    count: u16,
    items: Vec<ItemFields>,
    partner: (u8, u8),
    last_request: Duration,
    retries: u32,
}

/// The outcome of a finished upload, to answer a client that re-sends the item that ended it
/// (the last one, or the one refused) because our ACK was lost: PX4 answers such a duplicate
/// with the ACK again, and a client that hears nothing re-sends until it gives up.
#[derive(Debug, Clone, Copy)]
struct Finished {
    partner: (u8, u8),
    kind: MissionType,
    /// The item whose arrival ended the upload.
    seq: u16,
    result: MavMissionResult,
}

#[derive(Debug, Default)]
pub struct MissionService {
    plan: Plan,
    uploads: HashMap<LinkId, Upload>,
    finished: HashMap<LinkId, Finished>,
}

fn capacity(kind: MissionType) -> usize {
    match kind {
        MissionType::Mission => MISSION_CAPACITY,
        MissionType::Fence => FENCE_CAPACITY,
        MissionType::Rally => RALLY_CAPACITY,
    }
}

/// Checks one item of `kind` on its own.
fn check_item(kind: MissionType, seq: u16, f: &ItemFields) -> Result<(), ItemError> {
    match kind {
        MissionType::Mission => MissionItem::from_fields(seq, f).map(|_| ()),
        MissionType::Fence => FenceItem::from_fields(seq, f).map(|_| ()),
        MissionType::Rally => RallyPoint::from_fields(seq, f).map(|_| ()),
    }
}

/// The vehicle's own check of a complete, valid list before it replaces the stored one (a
/// mission's feasibility against the stored fence, its legs against known obstacles), given
/// the plan stored now.
pub type PlanCheck<'a> = dyn Fn(&Plan, &PlanList) -> Result<(), ItemError> + 'a;

fn kind_of(t: MavMissionType) -> Option<MissionType> {
    MissionType::from_mav(t)
}

impl MissionService {
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    pub fn set_plan(&mut self, plan: Plan) {
        self.plan = plan;
    }

    /// A link's peer left or a new one took its id: its upload and finished outcome go.
    pub fn forget_link(&mut self, link: LinkId) {
        self.uploads.remove(&link);
        self.finished.remove(&link);
    }

    /// Whether an upload is in progress on any link.
    pub fn uploading(&self) -> bool {
        !self.uploads.is_empty()
    }

    fn ack(link: LinkId, to: (u8, u8), kind: MissionType, result: MavMissionResult) -> Note {
        Note::Send(
            link,
            MavMessage::MISSION_ACK(MISSION_ACK_DATA {
                target_system: to.0,
                target_component: to.1,
                mavtype: result,
                mission_type: kind.to_mav(),
                opaque_id: 0,
            }),
        )
    }

    fn request(link: LinkId, to: (u8, u8), kind: MissionType, seq: u16) -> Note {
        Note::Send(
            link,
            MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system: to.0,
                target_component: to.1,
                mission_type: kind.to_mav(),
            }),
        )
    }

    /// A decoded mission-protocol message.
    pub fn handle(
        &mut self,
        link: LinkId,
        from: (u8, u8),
        frame: &Frame<'_>,
        msg: &MavMessage,
        now: Duration,
        check: &PlanCheck<'_>,
    ) -> Vec<Note> {
        match msg {
            MavMessage::MISSION_COUNT(m) => self.count(link, from, m, now),
            MavMessage::MISSION_ITEM_INT(_) | MavMessage::MISSION_ITEM(_) => {
                match RawMissionItem::from_payload(frame.message_id, frame.payload, frame.version) {
                    Ok(raw) => self.item(link, from, &raw, now, check),
                    Err(_) => Vec::new(),
                }
            }
            MavMessage::MISSION_REQUEST_LIST(m) => {
                let Some(kind) = kind_of(m.mission_type) else {
                    return Vec::new();
                };
                vec![Note::Send(
                    link,
                    MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                        count: self.plan.count(kind) as u16,
                        target_system: from.0,
                        target_component: from.1,
                        mission_type: kind.to_mav(),
                        opaque_id: 0,
                    }),
                )]
            }
            MavMessage::MISSION_REQUEST_INT(m) => {
                self.download(link, from, m.seq, m.mission_type, true)
            }
            MavMessage::MISSION_REQUEST(m) => {
                self.download(link, from, m.seq, m.mission_type, false)
            }
            MavMessage::MISSION_CLEAR_ALL(m) => {
                let kinds = if m.mission_type == MavMissionType::MAV_MISSION_TYPE_ALL {
                    vec![MissionType::Mission, MissionType::Fence, MissionType::Rally]
                } else {
                    match kind_of(m.mission_type) {
                        Some(k) => vec![k],
                        None => return Vec::new(),
                    }
                };
                for k in &kinds {
                    self.plan.clear(*k);
                }
                let mut out = vec![Note::Send(
                    link,
                    MavMessage::MISSION_ACK(MISSION_ACK_DATA {
                        target_system: from.0,
                        target_component: from.1,
                        mavtype: MavMissionResult::MAV_MISSION_ACCEPTED,
                        mission_type: m.mission_type,
                        opaque_id: 0,
                    }),
                )];
                out.push(Note::Cleared(kinds));
                out
            }
            MavMessage::MISSION_ACK(m) => {
                // A client cancelling its own upload. Other results mid-transfer (MAVSDK sends
                // UNSUPPORTED for a float request) do not end it.
                if m.mavtype == MavMissionResult::MAV_MISSION_OPERATION_CANCELLED {
                    if let Some(u) = self.uploads.get(&link) {
                        if u.partner == from {
                            let u = self.uploads.remove(&link).expect("present");
                            return vec![Note::TimedOut(format!(
                                "{} upload cancelled by the ground station at item {} of {}; previous plan kept",
                                u.kind,
                                u.items.len(),
                                u.count
                            ))];
                        }
                    }
                }
                Vec::new()
            }
            _ => Vec::new(),
        }
    }

    /// A mission item the dialect could not decode (an unknown command id).
    pub fn handle_raw(
        &mut self,
        link: LinkId,
        from: (u8, u8),
        frame: &Frame<'_>,
        now: Duration,
        check: &PlanCheck<'_>,
        system_id: u8,
    ) -> Vec<Note> {
        if frame.message_id != MISSION_ITEM_INT_DATA::ID
            && frame.message_id != MISSION_ITEM_DATA::ID
        {
            return Vec::new();
        }
        match RawMissionItem::from_payload(frame.message_id, frame.payload, frame.version) {
            Ok(raw) if for_us(system_id, raw.target_system, raw.target_component) => {
                self.item(link, from, &raw, now, check)
            }
            _ => Vec::new(),
        }
    }

    fn count(
        &mut self,
        link: LinkId,
        from: (u8, u8),
        m: &MISSION_COUNT_DATA,
        now: Duration,
    ) -> Vec<Note> {
        let Some(kind) = kind_of(m.mission_type) else {
            return Vec::new();
        };
        if let Some(u) = self.uploads.get(&link) {
            if u.partner != from {
                return vec![
                    Self::ack(link, from, kind, MavMissionResult::MAV_MISSION_DENIED),
                    Note::Rejected(format!(
                        "{kind} upload denied: another upload is in progress on this link"
                    )),
                ];
            }
        }
        self.uploads.remove(&link);
        self.finished.remove(&link);
        if let Err(e) = check_capacity(kind, usize::from(m.count), capacity(kind)) {
            return vec![
                Self::ack(link, from, kind, e.to_mav_mission_result()),
                Note::Rejected(format!("{kind} upload rejected: {e}")),
            ];
        }
        if m.count == 0 {
            self.plan.clear(kind);
            return vec![
                Self::ack(link, from, kind, MavMissionResult::MAV_MISSION_ACCEPTED),
                Note::Accepted(kind),
            ];
        }
        self.uploads.insert(
            link,
            Upload {
                kind,
                count: m.count,
                items: Vec::with_capacity(usize::from(m.count)),
                partner: from,
                last_request: now,
                retries: 0,
            },
        );
        vec![Self::request(link, from, kind, 0)]
    }

    fn item(
        &mut self,
        link: LinkId,
        from: (u8, u8),
        raw: &RawMissionItem,
        now: Duration,
        check: &PlanCheck<'_>,
    ) -> Vec<Note> {
        let Some(kind) = MissionType::from_wire(raw.mission_type) else {
            return Vec::new();
        };
        let Some(u) = self.uploads.get_mut(&link) else {
            // Our final ACK (accepting or refusing) was lost and the client re-sends the item
            // that ended the upload: the same ACK again.
            if let Some(f) = self.finished.get(&link) {
                if f.partner == from && f.kind == kind && raw.seq == f.seq {
                    return vec![Self::ack(link, from, kind, f.result)];
                }
            }
            return Vec::new();
        };
        if u.partner != from || u.kind != kind {
            return Vec::new();
        }
        let next = u.items.len() as u16;
        if raw.seq != next {
            // A duplicate or an item ahead of a lost one: ask again for the one we need.
            u.last_request = now;
            return vec![Self::request(link, from, kind, next)];
        }
        let fields = raw.fields();
        if let Err(e) = check_item(kind, raw.seq, &fields) {
            return self.finish(link, from, kind, raw.seq, Err(e));
        }
        u.items.push(fields);
        u.retries = 0;
        u.last_request = now;
        if u.items.len() < usize::from(u.count) {
            return vec![Self::request(link, from, kind, next + 1)];
        }
        let items = std::mem::take(&mut u.items);
        match PlanList::from_fields(kind, &items)
            .and_then(|list| check(&self.plan, &list).map(|()| list))
        {
            Ok(list) => {
                self.plan.replace(list);
                self.finish(link, from, kind, raw.seq, Ok(()))
            }
            Err(e) => self.finish(link, from, kind, raw.seq, Err(e)),
        }
    }

    fn finish(
        &mut self,
        link: LinkId,
        from: (u8, u8),
        kind: MissionType,
        seq: u16,
        r: Result<(), ItemError>,
    ) -> Vec<Note> {
        self.uploads.remove(&link);
        let (result, note) = match r {
            Ok(()) => (MavMissionResult::MAV_MISSION_ACCEPTED, Note::Accepted(kind)),
            Err(e) => (
                e.to_mav_mission_result(),
                Note::Rejected(format!("{kind} upload rejected: {e}; previous plan kept")),
            ),
        };
        self.finished.insert(
            link,
            Finished {
                partner: from,
                kind,
                seq,
                result,
            },
        );
        vec![Self::ack(link, from, kind, result), note]
    }

    fn download(
        &mut self,
        link: LinkId,
        from: (u8, u8),
        seq: u16,
        t: MavMissionType,
        int: bool,
    ) -> Vec<Note> {
        let Some(kind) = kind_of(t) else {
            return Vec::new();
        };
        let msg = if int {
            self.plan
                .mission_item_int(kind, seq, from.0, from.1)
                .map(MavMessage::MISSION_ITEM_INT)
        } else {
            self.plan
                .mission_item(kind, seq, from.0, from.1)
                .map(MavMessage::MISSION_ITEM)
        };
        match msg {
            Some(m) => vec![Note::Send(link, m)],
            None => vec![Self::ack(
                link,
                from,
                kind,
                MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
            )],
        }
    }

    /// Re-requests overdue items; abandons uploads that stopped.
    pub fn tick(&mut self, now: Duration) -> Vec<Note> {
        let mut out = Vec::new();
        let mut dead = Vec::new();
        for (link, u) in &mut self.uploads {
            if now.saturating_sub(u.last_request) < ITEM_TIMEOUT {
                continue;
            }
            if u.retries >= MAX_RETRIES {
                dead.push(*link);
                continue;
            }
            u.retries += 1;
            u.last_request = now;
            out.push(Self::request(
                *link,
                u.partner,
                u.kind,
                u.items.len() as u16,
            ));
        }
        for link in dead {
            let u = self.uploads.remove(&link).expect("present");
            out.push(Self::ack(
                link,
                u.partner,
                u.kind,
                MavMissionResult::MAV_MISSION_OPERATION_CANCELLED,
            ));
            out.push(Note::TimedOut(format!(
                "{} upload timed out waiting for item {} of {}; previous plan kept",
                u.kind,
                u.items.len(),
                u.count
            )));
        }
        out
    }
}
