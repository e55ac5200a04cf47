//! `[fleet]`: several vehicles in one launch, and each vehicle's own scenario.

use super::{ConfigError, Scenario, shorten, value};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Vehicles flown side by side by one launch: each its own plant and controller under
/// `rlilc/v1/<vehicle>/...` (ids from [`crate::services::Endpoint::fleet`]), one recorder and one
/// learner for all. Vehicle k (1-based) flies this scenario with seed `seed + k - 1` and the
/// changes of the k-th `[[fleet.vehicle]]` entry, if there is one; vehicle 1 with no entry is
/// exactly the single-vehicle run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Fleet {
    /// How many vehicles, 1 to [`MAX_FLEET_VEHICLES`].
    pub vehicles: u32,
    /// Per-vehicle changes, in vehicle order (the first entry is vehicle 1's; entries beyond
    /// `vehicles` are not flown, so `--vehicles 2` flies the first two of a longer list): each a partial
    /// scenario of the keys a vehicle may have of its own, [`FLEET_MEMBER_KEYS`] (e.g.
    /// `seed = 7`, `vehicle = { mass_kg = 0.6 }`, `noise = { accel_m_s2 = 0.2 }`,
    /// `pid = { u1_bias = "hover" }`). Run length, clock, trajectory and learning are the fleet's.
    #[schemars(with = "Vec<serde_json::Map<String, serde_json::Value>>")]
    pub vehicle: Vec<toml::Table>,
}

impl Default for Fleet {
    fn default() -> Self {
        Self { vehicles: 1, vehicle: Vec::new() }
    }
}

impl Fleet {
    /// One vehicle and no changes: the TOML leaves the section out.
    pub fn is_single(&self) -> bool {
        *self == Self::default()
    }

    /// Checks the section's own bound, the number of vehicles; each vehicle's scenario is checked
    /// by [`Scenario::fleet_scenarios`].
    pub(super) fn validate(&self) -> Result<(), ConfigError> {
        if !(1..=MAX_FLEET_VEHICLES).contains(&self.vehicles) {
            return Err(value(
                "fleet.vehicles",
                format!("must lie in [1, {MAX_FLEET_VEHICLES}], got {}", self.vehicles),
            ));
        }
        Ok(())
    }
}

/// The most vehicles one launch flies.
pub const MAX_FLEET_VEHICLES: u32 = 16;

/// The scenario keys a `[[fleet.vehicle]]` entry may set: the vehicle's physics, its
/// disturbances and seed, and its control law's own parameters.
pub const FLEET_MEMBER_KEYS: [&str; 8] = ["seed", "vehicle", "plant", "air", "noise", "pid", "ilc", "smc"];

impl Scenario {
    /// The scenario of each vehicle of the fleet, in order (one for a single vehicle: this
    /// scenario itself), each validated and with no fleet of its own. See [`Fleet`].
    pub fn fleet_scenarios(&self) -> Result<Vec<Scenario>, ConfigError> {
        if self.fleet.is_single() {
            return Ok(vec![self.clone()]);
        }
        let fleet = &self.fleet;
        fleet.validate()?;
        let mut base = self.clone();
        base.fleet = Fleet::default();
        // The seed is set on the typed scenario below: TOML's integers are i64, seeds u64.
        base.seed = 0;
        let base_table = match toml::Value::try_from(&base) {
            Ok(toml::Value::Table(t)) => t,
            _ => unreachable!("a scenario serializes to a table"),
        };
        (0..fleet.vehicles as usize)
            .map(|k| {
                let member_error = |source| ConfigError::Member { number: k + 1, source: Box::new(source) };
                let mut table = base_table.clone();
                for (key, change) in fleet.vehicle.get(k).into_iter().flatten() {
                    if !FLEET_MEMBER_KEYS.contains(&key.as_str()) {
                        return Err(member_error(value(
                            "fleet.vehicle",
                            format!(
                                "`{}` is not a key a vehicle of a fleet may set; those are {}",
                                shorten(key),
                                FLEET_MEMBER_KEYS.join(", ")
                            ),
                        )));
                    }
                    match (table.get_mut(key), change) {
                        (Some(toml::Value::Table(section)), toml::Value::Table(changes)) => {
                            section.extend(changes.iter().map(|(k, v)| (k.clone(), v.clone())));
                        }
                        _ => {
                            table.insert(key.clone(), change.clone());
                        }
                    }
                }
                let own_seed = fleet.vehicle.get(k).is_some_and(|e| e.contains_key("seed"));
                let mut member: Scenario =
                    toml::Value::Table(table).try_into().map_err(|e: toml::de::Error| {
                        member_error(ConfigError::Parse {
                            origin: "[[fleet.vehicle]]".into(),
                            message: shorten(e.message()),
                        })
                    })?;
                if !own_seed {
                    member.seed = self.seed.wrapping_add(k as u64);
                }
                member.validate().map_err(member_error)?;
                Ok(member)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::assert_refused;

    fn error_of(toml: &str) -> String {
        Scenario::from_toml(toml, "test").unwrap_err().to_string()
    }

    #[test]
    fn a_single_vehicle_has_no_fleet_section_and_is_its_own_fleet() {
        let single = Scenario::default();
        assert!(!single.to_toml().contains("fleet"));
        assert_eq!(single.fleet_scenarios().unwrap(), vec![single]);
    }

    #[test]
    fn each_vehicle_of_a_fleet_has_its_seed_and_its_changes() {
        let text = "seed = 10\n[fleet]\nvehicles = 3\n\
                    [[fleet.vehicle]]\n\
                    [[fleet.vehicle]]\nvehicle = { mass_kg = 0.6 }\nnoise = { accel_m_s2 = 0.0 }\n";
        let fleet = Scenario::from_toml(text, "test").unwrap();
        assert_eq!(Scenario::from_toml(&fleet.to_toml(), "round trip").unwrap(), fleet);
        let members = fleet.fleet_scenarios().unwrap();
        let base = Scenario { seed: 10, ..Scenario::default() };
        // Vehicle 1 with an empty entry is the single-vehicle run; the others differ only in
        // their seed and their own changes.
        assert_eq!(members[0], base);
        let mut second = Scenario { seed: 11, ..base.clone() };
        second.vehicle.mass_kg = 0.6;
        second.noise.accel_m_s2 = 0.0;
        assert_eq!(members[1], second);
        assert_eq!(members[2], Scenario { seed: 12, ..base.clone() });
        let own =
            Scenario::from_toml("[fleet]\nvehicles = 2\n[[fleet.vehicle]]\n[[fleet.vehicle]]\nseed = 0", "t");
        assert_eq!(own.unwrap().fleet_scenarios().unwrap()[1].seed, 0, "a vehicle's own seed wins");
        // Entries beyond the vehicles flown are not flown: `--vehicles 1` of that fleet is
        // vehicle 1 alone.
        let one = Scenario { fleet: Fleet { vehicles: 1, ..fleet.fleet.clone() }, ..fleet.clone() };
        assert_eq!(one.fleet_scenarios().unwrap(), vec![base]);
    }

    #[test]
    fn a_bad_fleet_is_named() {
        for (toml, expected) in [
            ("[fleet]\nvehicles = 0", "`fleet.vehicles`: must lie in [1, 16], got 0"),
            ("[fleet]\nvehicles = 17", "`fleet.vehicles`"),
            ("[fleet]\nvehicles = 2\n[[fleet.vehicle]]\nrun = { iterations = 3 }", "`run` is not a key"),
            (
                "[fleet]\nvehicles = 2\n[[fleet.vehicle]]\n[[fleet.vehicle]]\nvehicle = { mass_kg = -1.0 }",
                "fleet vehicle 2 ([[fleet.vehicle]] entry 2): invalid value for `vehicle.mass_kg`",
            ),
            ("[fleet]\nvehicles = 2\n[[fleet.vehicle]]\nvehicle = { mas_kg = 1.0 }", "mas_kg"),
            ("[fleet]\nvehicles = 2\n[[fleet.vehicle]]\nnoise = 3", "fleet vehicle 1"),
        ] {
            let e = error_of(toml);
            assert!(e.contains(expected), "{toml:?}: {e}");
        }
    }

    #[test]
    fn the_defaults_pass() {
        Fleet::default().validate().unwrap();
        Fleet { vehicles: MAX_FLEET_VEHICLES, ..Fleet::default() }.validate().unwrap();
    }

    #[test]
    fn each_bound_names_its_key() {
        for (bad, says) in [(0, "must lie in [1, 16], got 0"), (MAX_FLEET_VEHICLES + 1, "got 17")] {
            assert_refused(Fleet { vehicles: bad, ..Fleet::default() }.validate(), "fleet.vehicles", says);
        }
    }
}
