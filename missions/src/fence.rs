//! The geofence as zones: polygons and circles grouped from the flat item list the mission
//! protocol carries (MAVLink mission protocol, "Geofence" section: a polygon of N vertices is N
//! consecutive vertex items that all say N), plus the optional breach return point.

use crate::error::{ItemError, ItemErrorKind, SequenceFault};
use crate::item::{FenceItem, FenceZone, LatLon, MissionPosition, MissionType};
use crate::wire::{ParamCheck, PlanItem};

/// A polygon zone; vertices in order (QGC draws them clockwise; either winding is accepted).
#[derive(Debug, Clone, PartialEq)]
pub struct FencePolygon {
    pub zone: FenceZone,
    pub vertices: Vec<LatLon>,
}

/// A circular zone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FenceCircle {
    pub zone: FenceZone,
    pub center: LatLon,
    pub radius_m: f64,
}

/// All zones of a fence list, in list order within each kind.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Geofence {
    pub polygons: Vec<FencePolygon>,
    pub circles: Vec<FenceCircle>,
    pub return_point: Option<MissionPosition>,
}

impl Geofence {
    /// Groups a fence list. Errors name the first vertex of an incomplete polygon (param 1:
    /// its vertex count) or the second return point.
    pub fn from_items(items: &[FenceItem]) -> Result<Self, ItemError> {
        let mut fence = Geofence::default();
        let mut return_seq = None;
        let mut i = 0;
        while i < items.len() {
            let seq = u16::try_from(i).unwrap_or(u16::MAX);
            match &items[i] {
                FenceItem::PolygonVertex {
                    zone, vertex_count, ..
                } => {
                    let declared = *vertex_count;
                    let run: Vec<LatLon> = items[i..]
                        .iter()
                        .take(usize::from(declared))
                        .map_while(|item| match item {
                            FenceItem::PolygonVertex {
                                zone: z,
                                vertex_count: n,
                                position,
                            } if z == zone && *n == declared => Some(*position),
                            _ => None,
                        })
                        .collect();
                    if declared < 3 || run.len() != usize::from(declared) {
                        let fields = items[i].to_fields();
                        return Err(ParamCheck::new(MissionType::Fence, seq, &fields)
                            .vertex_run(declared, run.len()));
                    }
                    i += run.len();
                    fence.polygons.push(FencePolygon {
                        zone: *zone,
                        vertices: run,
                    });
                    continue;
                }
                FenceItem::Circle {
                    zone,
                    center,
                    radius_m,
                } => fence.circles.push(FenceCircle {
                    zone: *zone,
                    center: *center,
                    radius_m: *radius_m,
                }),
                FenceItem::ReturnPoint { position } => {
                    if let Some(first) = return_seq {
                        return Err(ItemError::new(
                            MissionType::Fence,
                            seq,
                            ItemErrorKind::InvalidSequence(SequenceFault::SecondReturnPoint {
                                first,
                            }),
                        ));
                    }
                    return_seq = Some(seq);
                    fence.return_point = Some(*position);
                }
            }
            i += 1;
        }
        Ok(fence)
    }

    /// The flat list, in the order QGC uploads it: polygons, circles, return point.
    pub fn to_items(&self) -> Vec<FenceItem> {
        let mut items = Vec::new();
        for p in &self.polygons {
            let vertex_count = u16::try_from(p.vertices.len()).unwrap_or(u16::MAX);
            items.extend(p.vertices.iter().map(|v| FenceItem::PolygonVertex {
                zone: p.zone,
                vertex_count,
                position: *v,
            }));
        }
        items.extend(self.circles.iter().map(|c| FenceItem::Circle {
            zone: c.zone,
            center: c.center,
            radius_m: c.radius_m,
        }));
        items.extend(
            self.return_point
                .map(|position| FenceItem::ReturnPoint { position }),
        );
        items
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ll(lat_deg: f64, lon_deg: f64) -> LatLon {
        LatLon { lat_deg, lon_deg }
    }

    #[test]
    fn items_group_into_zones_and_back() {
        let fence = Geofence {
            polygons: vec![
                FencePolygon {
                    zone: FenceZone::Inclusion { group: 0 },
                    vertices: vec![ll(47.0, 8.0), ll(47.1, 8.0), ll(47.1, 8.1)],
                },
                FencePolygon {
                    zone: FenceZone::Exclusion,
                    vertices: vec![
                        ll(47.05, 8.05),
                        ll(47.06, 8.05),
                        ll(47.06, 8.06),
                        ll(47.05, 8.06),
                    ],
                },
            ],
            circles: vec![FenceCircle {
                zone: FenceZone::Exclusion,
                center: ll(47.02, 8.02),
                radius_m: 15.0,
            }],
            return_point: Some(MissionPosition::relative_home(47.01, 8.01, 20.0)),
        };
        let items = fence.to_items();
        assert_eq!(items.len(), 3 + 4 + 1 + 1);
        assert_eq!(Geofence::from_items(&items), Ok(fence));
    }

    #[test]
    fn adjacent_polygons_of_the_same_kind_are_split_by_their_counts() {
        let v = |n, lat| FenceItem::PolygonVertex {
            zone: FenceZone::Inclusion { group: 0 },
            vertex_count: n,
            position: ll(lat, 8.0),
        };
        let items = [
            v(3, 1.0),
            v(3, 2.0),
            v(3, 3.0),
            v(3, 4.0),
            v(3, 5.0),
            v(3, 6.0),
        ];
        let fence = Geofence::from_items(&items).unwrap();
        assert_eq!(fence.polygons.len(), 2);
        assert_eq!(fence.polygons[1].vertices[0], ll(4.0, 8.0));
    }
}
