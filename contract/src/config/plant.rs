//! The vehicle the plant flies, where it is not the controller's model: `[plant]` (the true
//! vehicle's parameters, rotor lag, delays, drag, a thrust offset), `[air]` (wind and gusts) and
//! `[uncertainty]` (the set of plants the convergence certificate must hold for).
//!
//! The controller, its lifted model and its feedback know only `[vehicle]`, as the controller of a
//! real vehicle knows its nominal parameters. Without these sections the plant flies `[vehicle]`
//! itself and every number is what it was before they existed, bit for bit. `docs/CONTROL.md`
//! gives each term's equation, units and sources.

use super::{ConfigError, Num, Scenario, Vehicle, value, within};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The longest delay of the loop a scenario may declare [s].
pub const MAX_DELAY_S: f64 = 1.0;
/// The slowest rotor a scenario may declare [s].
pub const MAX_MOTOR_TIME_CONSTANT_S: f64 = 1.0;

/// Where the true vehicle differs from `[vehicle]`. Every key of `[vehicle]` may be set here
/// (absent: the model's value); the rest are physics no model of the controller has.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Plant {
    /// True mass [kg] (`vehicle.mass_kg`'s bounds).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mass_kg: Option<f64>,
    /// True roll inertia [kg m^2].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub jxx_kg_m2: Option<f64>,
    /// True pitch inertia [kg m^2].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub jyy_kg_m2: Option<f64>,
    /// True yaw inertia [kg m^2].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub jzz_kg_m2: Option<f64>,
    /// True arm length [m].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub arm_length_m: Option<f64>,
    /// True thrust coefficient C_T [N/(rad/s)^2]. The vehicle's rotor controllers turn a
    /// commanded force into a speed with the model's coefficient, so each rotor produces
    /// C_T,true / C_T,model times the force asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub thrust_coeff: Option<f64>,
    /// True reaction-torque coefficient C_m [N m/(rad/s)^2].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub moment_coeff: Option<f64>,
    /// True largest rotor speed [rad/s].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_rotor_speed_rad_s: Option<f64>,
    /// True rotor time constant [s] (`vehicle.motor_time_constant_s`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub motor_time_constant_s: Option<f64>,
    /// True delay from a command to the rotors [s] (`vehicle.command_delay_s`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub command_delay_s: Option<f64>,
    /// Delay of the measurements: each state reports the vehicle as it was this long ago [s],
    /// a whole number of periods in [0, [`MAX_DELAY_S`]].
    pub sensing_delay_s: f64,
    /// Linear frame drag per NED axis, F = -c (v - v_air) [N s/m], each in [0, 100].
    pub frame_drag_n_s_m: [f64; 3],
    /// Rotor (induced) drag: a force in the rotor plane of k U1 per m/s of airspeed in that plane,
    /// F = -k U1 (I - b3 b3^T)(v - v_air) [s/m], in [0, 10].
    pub rotor_drag_s_m: f64,
    /// A thrust the vehicle adds to what it is asked for, along the body's thrust axis [N]
    /// (a hover throttle set wrong), within +-1 times the model's weight.
    pub thrust_offset_n: f64,
}

impl Plant {
    /// No section: the plant flies the model.
    pub fn is_nominal(&self) -> bool {
        *self == Self::default()
    }

    /// `model` with this section's changes: the true vehicle's parameters.
    pub fn vehicle(&self, model: &Vehicle) -> Vehicle {
        Vehicle {
            mass_kg: self.mass_kg.unwrap_or(model.mass_kg),
            jxx_kg_m2: self.jxx_kg_m2.unwrap_or(model.jxx_kg_m2),
            jyy_kg_m2: self.jyy_kg_m2.unwrap_or(model.jyy_kg_m2),
            jzz_kg_m2: self.jzz_kg_m2.unwrap_or(model.jzz_kg_m2),
            arm_length_m: self.arm_length_m.unwrap_or(model.arm_length_m),
            thrust_coeff: self.thrust_coeff.unwrap_or(model.thrust_coeff),
            moment_coeff: self.moment_coeff.unwrap_or(model.moment_coeff),
            max_rotor_speed_rad_s: self.max_rotor_speed_rad_s.unwrap_or(model.max_rotor_speed_rad_s),
            motor_time_constant_s: self.motor_time_constant_s.unwrap_or(model.motor_time_constant_s),
            command_delay_s: self.command_delay_s.unwrap_or(model.command_delay_s),
            gravity_m_s2: model.gravity_m_s2,
        }
    }

    /// Checks the section against the model `[vehicle]` at the period `dt_s`: the true vehicle
    /// passes `[vehicle]`'s own check (its errors named by the `[plant]` key), then the terms
    /// beyond it.
    pub(super) fn validate(&self, model: &Vehicle, dt_s: f64) -> Result<(), ConfigError> {
        self.vehicle(model).validate(dt_s).map_err(|e| match e {
            ConfigError::Value { key, message } => {
                let key = PLANT_KEYS.iter().find(|(v, _)| *v == key).map_or(key, |(_, p)| p);
                ConfigError::Value {
                    key,
                    message: format!("{message} (the true vehicle: [vehicle] with [plant]'s changes)"),
                }
            }
            other => other,
        })?;
        whole_periods("plant.sensing_delay_s", self.sensing_delay_s, dt_s)?;
        for x in self.frame_drag_n_s_m {
            within("plant.frame_drag_n_s_m", x, 0.0, 100.0, "N s/m")?;
        }
        within("plant.rotor_drag_s_m", self.rotor_drag_s_m, 0.0, 10.0, "s/m")?;
        let weight = model.hover_thrust_n();
        within("plant.thrust_offset_n", self.thrust_offset_n, -weight, weight, "N (+-1 weight)")?;
        Ok(())
    }

    /// Frame or rotor drag, through which alone the air acts on the vehicle.
    fn has_drag(&self) -> bool {
        self.frame_drag_n_s_m.iter().any(|&c| c > 0.0) || self.rotor_drag_s_m > 0.0
    }
}

/// The air the vehicle flies through. It acts only through the plant's drag.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Air {
    /// Constant wind, the air's velocity [m/s, NED], each axis in [-50, 50].
    pub wind_m_s: [f64; 3],
    /// Gust intensity: the standard deviation of each axis's turbulence [m/s], in [0, 20].
    pub gust_m_s: f64,
    /// Correlation time of the turbulence (a first-order Gauss-Markov process per axis,
    /// the Dryden model's low-order form) [s], in [0.05, 600].
    pub gust_time_constant_s: f64,
    /// The share of the turbulence's variance that is the same in every iteration (what ILC can
    /// learn); the rest is fresh each iteration. In [0, 1].
    pub gust_repeating_fraction: f64,
}

impl Default for Air {
    fn default() -> Self {
        Self { wind_m_s: [0.0; 3], gust_m_s: 0.0, gust_time_constant_s: 2.0, gust_repeating_fraction: 0.5 }
    }
}

impl Air {
    /// Still air: the TOML leaves the section out.
    pub fn is_still(&self) -> bool {
        *self == Self::default()
    }

    /// Checks the section; moving air needs `plant`'s drag to act on the vehicle.
    pub(super) fn validate(&self, plant: &Plant) -> Result<(), ConfigError> {
        for x in self.wind_m_s {
            within("air.wind_m_s", x, -50.0, 50.0, "m/s")?;
        }
        within("air.gust_m_s", self.gust_m_s, 0.0, 20.0, "m/s")?;
        within("air.gust_time_constant_s", self.gust_time_constant_s, 0.05, 600.0, "s")?;
        within("air.gust_repeating_fraction", self.gust_repeating_fraction, 0.0, 1.0, "")?;
        let moving = self.wind_m_s.iter().any(|&w| w != 0.0) || self.gust_m_s > 0.0;
        if moving && !plant.has_drag() {
            return Err(value(
                "air.wind_m_s",
                "the air moves the vehicle only through drag: set plant.frame_drag_n_s_m or plant.rotor_drag_s_m \
                 (a real frame's is about 0.1-0.5 N s/m)"
                    .into(),
            ));
        }
        Ok(())
    }
}

/// The plants the convergence certificate must hold for, around the model `[vehicle]`: each
/// range `[low, high]`. The certificate is evaluated on every corner of the box and its centre
/// (`rlilc_controller::certificate`), and on `[plant]` when there is one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Uncertainty {
    /// True mass over the model's, in [0.1, 10].
    pub mass_factor: [f64; 2],
    /// True roll and pitch inertia over the model's, in [0.1, 10].
    pub inertia_factor: [f64; 2],
    /// Rotor time constant [s], in [0, [`MAX_MOTOR_TIME_CONSTANT_S`]].
    pub motor_time_constant_s: [f64; 2],
    /// Delay from command to rotors [s], whole periods in [0, [`MAX_DELAY_S`]].
    pub command_delay_s: [f64; 2],
}

impl Default for Uncertainty {
    fn default() -> Self {
        Self {
            mass_factor: [1.0, 1.0],
            inertia_factor: [1.0, 1.0],
            motor_time_constant_s: [0.0, 0.0],
            command_delay_s: [0.0, 0.0],
        }
    }
}

impl Uncertainty {
    /// No set declared: the TOML leaves the section out.
    pub fn is_none(&self) -> bool {
        *self == Self::default()
    }

    /// The plants the certificate checks, as `[plant]` sections over the model: every corner of
    /// the box (ranges of zero width count once) and its centre (its delay rounded to whole
    /// periods of `dt_s`). Empty without a set.
    pub fn samples(&self, model: &Vehicle, dt_s: f64) -> Vec<Plant> {
        if self.is_none() {
            return Vec::new();
        }
        let ranges =
            [self.mass_factor, self.inertia_factor, self.motor_time_constant_s, self.command_delay_s];
        let plant = |x: [f64; 4]| Plant {
            mass_kg: Some(model.mass_kg * x[0]),
            jxx_kg_m2: Some(model.jxx_kg_m2 * x[1]),
            jyy_kg_m2: Some(model.jyy_kg_m2 * x[1]),
            motor_time_constant_s: Some(x[2]),
            command_delay_s: Some(delay_periods(x[3], dt_s) as f64 * dt_s),
            ..Plant::default()
        };
        let mut out = Vec::new();
        let wide: Vec<usize> = (0..4).filter(|&i| ranges[i][0] != ranges[i][1]).collect();
        for corner in 0..(1usize << wide.len()) {
            let mut x = ranges.map(|r| r[0]);
            for (bit, &i) in wide.iter().enumerate() {
                if corner & (1 << bit) != 0 {
                    x[i] = ranges[i][1];
                }
            }
            out.push(plant(x));
        }
        if !wide.is_empty() {
            out.push(plant(ranges.map(|r| 0.5 * (r[0] + r[1]))));
        }
        out
    }

    /// Checks the section: each range within its bounds, the delays whole periods of `dt_s`, and
    /// every plant of the set around the model `[vehicle]` a valid vehicle.
    pub(super) fn validate(&self, model: &Vehicle, dt_s: f64) -> Result<(), ConfigError> {
        for (key, range, lo, hi) in [
            ("uncertainty.mass_factor", self.mass_factor, 0.1, 10.0),
            ("uncertainty.inertia_factor", self.inertia_factor, 0.1, 10.0),
            ("uncertainty.motor_time_constant_s", self.motor_time_constant_s, 0.0, MAX_MOTOR_TIME_CONSTANT_S),
            ("uncertainty.command_delay_s", self.command_delay_s, 0.0, MAX_DELAY_S),
        ] {
            within(key, range[0], lo, hi, "")?;
            within(key, range[1], lo, hi, "")?;
            if range[1] < range[0] {
                return Err(value(
                    key,
                    format!("[{}, {}] is not a range: low above high", Num(range[0]), Num(range[1])),
                ));
            }
        }
        for x in self.command_delay_s {
            whole_periods("uncertainty.command_delay_s", x, dt_s)?;
        }
        for (k, sample) in self.samples(model, dt_s).iter().enumerate() {
            sample.vehicle(model).validate(dt_s).map_err(|e| {
                value(
                    "uncertainty",
                    format!(
                        "the set's plant {} (a corner or the centre of the box) is not a valid vehicle: {e}",
                        k + 1
                    ),
                )
            })?;
        }
        Ok(())
    }
}

/// The whole number of periods `delay_s` is (validated: it is one).
pub fn delay_periods(delay_s: f64, dt_s: f64) -> usize {
    (delay_s / dt_s).round() as usize
}

/// The fraction of the gap to its command a rotor with time constant `tau_s` closes in one
/// period: 1 - exp(-dt / tau), the exact sampling of dF/dt = (F_cmd - F) / tau (1: no lag).
pub fn rotor_lag_step(tau_s: f64, dt_s: f64) -> f64 {
    if tau_s > 0.0 { 1.0 - (-dt_s / tau_s).exp() } else { 1.0 }
}

impl Scenario {
    /// The vehicle the plant flies: `[vehicle]` with `[plant]`'s changes.
    pub fn true_vehicle(&self) -> Vehicle {
        self.plant.vehicle(&self.vehicle)
    }

    /// The keys of the terms the true vehicle has beyond the paper's rigid body (whose mass,
    /// inertia and arm may differ from the model's): rotor lag, delays, a thrust or torque
    /// coefficient of its own, drag, a thrust offset, moving air. Empty: the paper's equations.
    pub fn terms_beyond_the_paper(&self) -> Vec<&'static str> {
        let (model, truth, p) = (&self.vehicle, self.true_vehicle(), &self.plant);
        [
            ("motor_time_constant_s", truth.motor_time_constant_s > 0.0),
            ("command_delay_s", truth.command_delay_s > 0.0),
            ("thrust_coeff", truth.thrust_coeff != model.thrust_coeff),
            ("moment_coeff", truth.moment_coeff != model.moment_coeff),
            ("sensing_delay_s", p.sensing_delay_s > 0.0),
            ("frame_drag_n_s_m", p.frame_drag_n_s_m.iter().any(|&c| c > 0.0)),
            ("rotor_drag_s_m", p.rotor_drag_s_m > 0.0),
            ("thrust_offset_n", p.thrust_offset_n != 0.0),
            ("[air]", !self.air.is_still()),
        ]
        .into_iter()
        .filter_map(|(key, set)| set.then_some(key))
        .collect()
    }
}

/// `[vehicle]` keys as `[plant]` keys, for errors found in the true vehicle.
const PLANT_KEYS: [(&str, &str); 12] = [
    ("vehicle.mass_kg", "plant.mass_kg"),
    ("vehicle.jxx_kg_m2", "plant.jxx_kg_m2"),
    ("vehicle.jyy_kg_m2", "plant.jyy_kg_m2"),
    ("vehicle.jzz_kg_m2", "plant.jzz_kg_m2"),
    ("vehicle.arm_length_m", "plant.arm_length_m"),
    ("vehicle.thrust_coeff", "plant.thrust_coeff"),
    ("vehicle.moment_coeff", "plant.moment_coeff"),
    ("vehicle.max_rotor_speed_rad_s", "plant.max_rotor_speed_rad_s"),
    ("vehicle.motor_time_constant_s", "plant.motor_time_constant_s"),
    ("vehicle.command_delay_s", "plant.command_delay_s"),
    ("vehicle.gravity_m_s2", "plant.gravity_m_s2"),
    ("vehicle.sensing_delay_s", "plant.sensing_delay_s"),
];

/// Checks a delay: a whole number of periods in [0, [`MAX_DELAY_S`]].
pub(super) fn whole_periods(key: &'static str, delay_s: f64, dt_s: f64) -> Result<(), ConfigError> {
    within(key, delay_s, 0.0, MAX_DELAY_S, "s")?;
    let periods = delay_s / dt_s;
    if (periods - periods.round()).abs() > 1e-6 {
        return Err(value(
            key,
            format!("must be a whole number of timing.dt_s = {} periods, got {} s", Num(dt_s), Num(delay_s)),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::assert_refused;

    #[test]
    fn without_the_sections_the_plant_is_the_model() {
        let s = Scenario::default();
        assert!(s.plant.is_nominal() && s.air.is_still() && s.uncertainty.is_none());
        assert_eq!(s.true_vehicle(), s.vehicle);
        let text = s.to_toml();
        for section in ["[plant]", "[air]", "[uncertainty]", "motor_time_constant_s", "command_delay_s"] {
            assert!(!text.contains(section), "{section} printed for the default scenario");
        }
    }

    #[test]
    fn a_plant_section_changes_only_the_plant() {
        let s = Scenario::from_toml(
            "[plant]\nmass_kg = 1.875\njxx_kg_m2 = 0.05\njyy_kg_m2 = 0.05\ncommand_delay_s = 0.08\n",
            "t",
        )
        .unwrap();
        let v = s.true_vehicle();
        assert_eq!((v.mass_kg, v.jxx_kg_m2, v.command_delay_s), (1.875, 0.05, 0.08));
        assert_eq!(v.jzz_kg_m2, s.vehicle.jzz_kg_m2);
        assert_eq!(s.vehicle, Vehicle::default(), "the model keeps [vehicle]");
        let back = Scenario::from_toml(&s.to_toml(), "round trip").unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn bad_plant_values_are_named_by_their_plant_key() {
        for (text, key) in [
            ("[plant]\nmass_kg = -1.0", "plant.mass_kg"),
            ("[plant]\ncommand_delay_s = 0.015", "plant.command_delay_s"),
            ("[plant]\nsensing_delay_s = 2.0", "plant.sensing_delay_s"),
            ("[plant]\nrotor_drag_s_m = nan", "plant.rotor_drag_s_m"),
            ("[plant]\nthrust_offset_n = 100.0", "plant.thrust_offset_n"),
            ("[air]\nwind_m_s = [3.0, 0.0, 0.0]", "air.wind_m_s"),
            (
                "[plant]\nframe_drag_n_s_m = [0.3, 0.3, 0.3]\n[air]\ngust_repeating_fraction = 2.0",
                "air.gust_repeating_fraction",
            ),
            ("[uncertainty]\nmass_factor = [1.25, 0.8]", "uncertainty.mass_factor"),
            ("[uncertainty]\ncommand_delay_s = [0.0, 0.013]", "uncertainty.command_delay_s"),
        ] {
            let err = Scenario::from_toml(text, "t").unwrap_err().to_string();
            assert!(err.contains(&format!("`{key}`")), "{text}: {err}");
        }
    }

    #[test]
    fn the_uncertainty_box_is_sampled_at_its_corners_and_centre() {
        let mut u = Uncertainty::default();
        assert!(u.samples(&Vehicle::default(), 0.01).is_empty());
        u.inertia_factor = [1.0, 3.0];
        u.command_delay_s = [0.0, 0.08];
        let samples = u.samples(&Vehicle::default(), 0.01);
        assert_eq!(samples.len(), 5, "4 corners and the centre");
        let jxx: Vec<f64> = samples.iter().map(|p| p.jxx_kg_m2.unwrap() / 1.745e-2).collect();
        assert!(jxx.iter().any(|&f| (f - 3.0).abs() < 1e-12) && jxx.iter().any(|&f| (f - 2.0).abs() < 1e-12));
    }

    #[test]
    fn the_defaults_pass() {
        let model = Vehicle::default();
        Plant::default().validate(&model, 0.01).unwrap();
        Air::default().validate(&Plant::default()).unwrap();
        Uncertainty::default().validate(&model, 0.01).unwrap();
    }

    #[test]
    fn each_bound_of_the_plant_names_its_key() {
        let (model, ok) = (Vehicle::default(), Plant::default());
        let true_vehicle = "(the true vehicle: [vehicle] with [plant]'s changes)";
        for (bad, key, says) in [
            (Plant { mass_kg: Some(-1.0), ..ok.clone() }, "plant.mass_kg", true_vehicle),
            (Plant { jzz_kg_m2: Some(1.0), ..ok.clone() }, "plant.jzz_kg_m2", "exceeds the sum"),
            (
                Plant { max_rotor_speed_rad_s: Some(100.0), ..ok.clone() },
                "plant.max_rotor_speed_rad_s",
                "hover",
            ),
            (
                Plant { motor_time_constant_s: Some(2.0), ..ok.clone() },
                "plant.motor_time_constant_s",
                "got 2",
            ),
            (Plant { command_delay_s: Some(0.015), ..ok.clone() }, "plant.command_delay_s", "whole number"),
            (Plant { sensing_delay_s: -0.01, ..ok.clone() }, "plant.sensing_delay_s", "[0, 1] s, got -0.01"),
            (Plant { sensing_delay_s: 2.0, ..ok.clone() }, "plant.sensing_delay_s", "got 2"),
            (Plant { sensing_delay_s: 0.015, ..ok.clone() }, "plant.sensing_delay_s", "whole number"),
            (
                Plant { frame_drag_n_s_m: [0.0, -0.1, 0.0], ..ok.clone() },
                "plant.frame_drag_n_s_m",
                "got -0.1",
            ),
            (
                Plant { frame_drag_n_s_m: [101.0, 0.0, 0.0], ..ok.clone() },
                "plant.frame_drag_n_s_m",
                "[0, 100] N s/m",
            ),
            (Plant { rotor_drag_s_m: -0.1, ..ok.clone() }, "plant.rotor_drag_s_m", "got -0.1"),
            (
                Plant { rotor_drag_s_m: f64::NAN, ..ok.clone() },
                "plant.rotor_drag_s_m",
                "[0, 10] s/m, got NaN",
            ),
            (Plant { thrust_offset_n: -15.0, ..ok.clone() }, "plant.thrust_offset_n", "[-14.715, 14.715] N"),
            (Plant { thrust_offset_n: 100.0, ..ok.clone() }, "plant.thrust_offset_n", "got 100"),
        ] {
            assert_refused(bad.validate(&model, 0.01), key, says);
        }
    }

    #[test]
    fn each_bound_of_the_air_names_its_key() {
        let ok = Air::default();
        let drag = Plant { frame_drag_n_s_m: [0.3; 3], ..Plant::default() };
        for (bad, plant, key, says) in [
            (Air { wind_m_s: [-51.0, 0.0, 0.0], ..ok.clone() }, &drag, "air.wind_m_s", "[-50, 50] m/s"),
            (Air { wind_m_s: [0.0, 0.0, 51.0], ..ok.clone() }, &drag, "air.wind_m_s", "got 51"),
            (Air { gust_m_s: -1.0, ..ok.clone() }, &drag, "air.gust_m_s", "[0, 20] m/s, got -1"),
            (Air { gust_m_s: 21.0, ..ok.clone() }, &drag, "air.gust_m_s", "got 21"),
            (
                Air { gust_time_constant_s: 0.04, ..ok.clone() },
                &drag,
                "air.gust_time_constant_s",
                "[0.05, 600] s",
            ),
            (Air { gust_time_constant_s: 601.0, ..ok.clone() }, &drag, "air.gust_time_constant_s", "got 601"),
            (
                Air { gust_repeating_fraction: -0.1, ..ok.clone() },
                &drag,
                "air.gust_repeating_fraction",
                "[0, 1]",
            ),
            (
                Air { gust_repeating_fraction: 2.0, ..ok.clone() },
                &drag,
                "air.gust_repeating_fraction",
                "got 2",
            ),
            (
                Air { wind_m_s: [3.0, 0.0, 0.0], ..ok.clone() },
                &Plant::default(),
                "air.wind_m_s",
                "only through drag",
            ),
            (Air { gust_m_s: 1.0, ..ok.clone() }, &Plant::default(), "air.wind_m_s", "only through drag"),
        ] {
            assert_refused(bad.validate(plant), key, says);
        }
        let rotor_drag = Plant { rotor_drag_s_m: 0.1, ..Plant::default() };
        Air { wind_m_s: [3.0, -2.0, 0.0], gust_m_s: 1.0, ..ok }.validate(&rotor_drag).unwrap();
    }

    #[test]
    fn each_bound_of_the_uncertainty_names_its_key() {
        let (model, ok) = (Vehicle::default(), Uncertainty::default());
        for (bad, key, says) in [
            (Uncertainty { mass_factor: [0.05, 1.0], ..ok.clone() }, "uncertainty.mass_factor", "[0.1, 10]"),
            (Uncertainty { mass_factor: [1.0, 11.0], ..ok.clone() }, "uncertainty.mass_factor", "got 11"),
            (
                Uncertainty { mass_factor: [1.25, 0.8], ..ok.clone() },
                "uncertainty.mass_factor",
                "low above high",
            ),
            (
                Uncertainty { inertia_factor: [0.05, 1.0], ..ok.clone() },
                "uncertainty.inertia_factor",
                "got 0.05",
            ),
            (
                Uncertainty { inertia_factor: [1.0, 11.0], ..ok.clone() },
                "uncertainty.inertia_factor",
                "got 11",
            ),
            (
                Uncertainty { inertia_factor: [2.0, 1.0], ..ok.clone() },
                "uncertainty.inertia_factor",
                "[2, 1] is not",
            ),
            (
                Uncertainty { motor_time_constant_s: [-0.1, 0.0], ..ok.clone() },
                "uncertainty.motor_time_constant_s",
                "got -0.1",
            ),
            (
                Uncertainty { motor_time_constant_s: [0.0, 1.1], ..ok.clone() },
                "uncertainty.motor_time_constant_s",
                "[0, 1], got 1.1",
            ),
            (
                Uncertainty { motor_time_constant_s: [0.1, 0.0], ..ok.clone() },
                "uncertainty.motor_time_constant_s",
                "low above high",
            ),
            (
                Uncertainty { command_delay_s: [-0.1, 0.0], ..ok.clone() },
                "uncertainty.command_delay_s",
                "got -0.1",
            ),
            (
                Uncertainty { command_delay_s: [0.0, 1.1], ..ok.clone() },
                "uncertainty.command_delay_s",
                "got 1.1",
            ),
            (
                Uncertainty { command_delay_s: [0.1, 0.0], ..ok.clone() },
                "uncertainty.command_delay_s",
                "low above",
            ),
            (
                Uncertainty { command_delay_s: [0.0, 0.013], ..ok.clone() },
                "uncertainty.command_delay_s",
                "whole",
            ),
            (
                Uncertainty { mass_factor: [1.0, 10.0], ..ok.clone() },
                "uncertainty",
                "the set's plant 2 (a corner or the centre of the box) is not a valid vehicle: invalid value for \
                 `vehicle.max_rotor_speed_rad_s`",
            ),
        ] {
            assert_refused(bad.validate(&model, 0.01), key, says);
        }
    }
}
