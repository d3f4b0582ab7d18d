//! The schema of preset files: one [`FieldInfo`] per field of [`PlantParams`], with its section,
//! its name in the file (the struct field without its unit suffix), its dimension and the range
//! physics allows. The table is data so that the parser, the error messages and generated docs
//! read the same thing; a test checks that it covers every field of [`PlantParams`].

use crate::params::{Choice, CircuitKind, FrictionModel, PlantParams, ShuttleModel};
use crate::units::Dimension;

/// One end of a [`Range`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Bound {
    /// No limit on this side.
    Open,
    /// The limit itself is allowed.
    Inclusive(f64),
    /// The limit itself is not allowed.
    Exclusive(f64),
}

/// The physically meaningful values of a field, in its stored unit (always finite too).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    /// Lower end.
    pub min: Bound,
    /// Upper end.
    pub max: Bound,
}

impl Range {
    /// Whether `x` (stored unit) is finite and inside the range.
    pub fn contains(&self, x: f64) -> bool {
        let above = match self.min {
            Bound::Open => true,
            Bound::Inclusive(m) => x >= m,
            Bound::Exclusive(m) => x > m,
        };
        let below = match self.max {
            Bound::Open => true,
            Bound::Inclusive(m) => x <= m,
            Bound::Exclusive(m) => x < m,
        };
        x.is_finite() && above && below
    }

    /// The range as text, e.g. "> 0 m", "≥ 0 kg", "in [0, 1)", "finite".
    pub fn describe(&self, unit: &str) -> String {
        let unit = if unit == "1" || unit.is_empty() {
            String::new()
        } else {
            format!(" {unit}")
        };
        let num = super::read::fmt_num;
        match (self.min, self.max) {
            (Bound::Open, Bound::Open) => "finite".to_owned(),
            (Bound::Inclusive(m), Bound::Open) => format!("≥ {}{unit}", num(m)),
            (Bound::Exclusive(m), Bound::Open) => format!("> {}{unit}", num(m)),
            (Bound::Open, Bound::Inclusive(m)) => format!("≤ {}{unit}", num(m)),
            (Bound::Open, Bound::Exclusive(m)) => format!("< {}{unit}", num(m)),
            (lo, hi) => {
                let (l, a) = match lo {
                    Bound::Inclusive(m) => ('[', m),
                    Bound::Exclusive(m) => ('(', m),
                    Bound::Open => unreachable!("handled above"),
                };
                let (h, b) = match hi {
                    Bound::Inclusive(m) => (']', m),
                    Bound::Exclusive(m) => (')', m),
                    Bound::Open => unreachable!("handled above"),
                };
                format!("in {l}{}, {}{h}{unit}", num(a), num(b))
            }
        }
    }
}

/// Strictly positive.
pub const POSITIVE: Range = Range {
    min: Bound::Exclusive(0.0),
    max: Bound::Open,
};
/// Zero or positive.
pub const NON_NEGATIVE: Range = Range {
    min: Bound::Inclusive(0.0),
    max: Bound::Open,
};
/// Any finite value.
pub const FINITE: Range = Range {
    min: Bound::Open,
    max: Bound::Open,
};
/// A fraction in [0, 1].
pub const UNIT_INTERVAL: Range = Range {
    min: Bound::Inclusive(0.0),
    max: Bound::Inclusive(1.0),
};
/// A fraction in [0, 1).
pub const FRACTION_BELOW_ONE: Range = Range {
    min: Bound::Inclusive(0.0),
    max: Bound::Exclusive(1.0),
};
/// At least one.
pub const AT_LEAST_ONE: Range = Range {
    min: Bound::Inclusive(1.0),
    max: Bound::Open,
};
/// A gauge pressure between absolute vacuum and atmosphere.
pub const SUB_ATMOSPHERIC: Range = Range {
    min: Bound::Inclusive(-crate::params::ATMOSPHERIC_PRESSURE_PA),
    max: Bound::Inclusive(0.0),
};

/// What a field holds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FieldKind {
    /// A number with a unit of this dimension (a whole number for [`Dimension::Count`]).
    Quantity(Dimension),
    /// One of these strings, without a unit.
    Choice(&'static [&'static str]),
}

/// Where a field lives in [`PlantParams`].
#[derive(Clone, Copy)]
pub(crate) enum Access {
    /// An `f64` field.
    Real(fn(&mut PlantParams) -> &mut f64),
    /// A `u32` field (whole counts).
    Whole(fn(&mut PlantParams) -> &mut u32),
    /// An enumerated field ([`Choice`]): reads its name, and sets it from a name (false for an
    /// unknown name).
    Choice {
        get: fn(&PlantParams) -> &'static str,
        set: fn(&mut PlantParams, &str) -> bool,
    },
}

/// One field of a preset file.
#[derive(Clone, Copy)]
pub struct FieldInfo {
    /// Section (`[cylinder]`), the name of the [`PlantParams`] member.
    pub section: &'static str,
    /// Key in the file: the struct field without its unit suffix (`piston_diameter`).
    pub name: &'static str,
    /// The struct field it fills (`piston_diameter_m`).
    pub param: &'static str,
    /// Number with a dimension, or a choice of strings.
    pub kind: FieldKind,
    /// Allowed values in the stored unit.
    pub range: Range,
    /// Why values outside the range are rejected.
    pub why: &'static str,
    pub(crate) access: Access,
}

impl std::fmt::Debug for FieldInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FieldInfo")
            .field("section", &self.section)
            .field("name", &self.name)
            .field("param", &self.param)
            .field("kind", &self.kind)
            .field("range", &self.range)
            .finish_non_exhaustive()
    }
}

impl FieldInfo {
    /// Dotted name in files and messages: `cylinder.piston_diameter`.
    pub fn path(&self) -> String {
        format!("{}.{}", self.section, self.name)
    }

    /// This field's dotted name is `path` (compared without forming it).
    pub fn has_path(&self, path: &str) -> bool {
        path.strip_prefix(self.section)
            .and_then(|rest| rest.strip_prefix('.'))
            .is_some_and(|name| name == self.name)
    }

    /// The stored unit (`m`, `Pa`, `mA`; empty for a choice).
    pub fn base_unit(&self) -> &'static str {
        match self.kind {
            FieldKind::Quantity(d) => d.base_unit(),
            FieldKind::Choice(_) => "",
        }
    }

    /// The numeric value of this field in `params` (`None` for a choice).
    pub fn get(&self, params: &PlantParams) -> Option<f64> {
        let mut copy = *params;
        match self.access {
            Access::Real(f) => Some(*f(&mut copy)),
            Access::Whole(f) => Some(f64::from(*f(&mut copy))),
            Access::Choice { .. } => None,
        }
    }

    /// Sets this numeric field of `params` to `value` in the stored unit; false (and nothing
    /// set) for a choice, or for a value outside the field's range or not a whole count.
    pub fn set(&self, params: &mut PlantParams, value: f64) -> bool {
        if !self.range.contains(value) {
            return false;
        }
        match self.access {
            Access::Real(f) => *f(params) = value,
            Access::Whole(f) if value.fract() == 0.0 => *f(params) = value as u32,
            _ => return false,
        }
        true
    }

    /// The textual value of a choice field in `params` (`None` for numbers).
    pub fn get_choice(&self, params: &PlantParams) -> Option<&'static str> {
        match self.access {
            Access::Choice { get, .. } => Some(get(params)),
            _ => None,
        }
    }
}

macro_rules! choice {
    ($section:ident . $param:ident, $name:literal, $type:ty, $why:expr) => {
        FieldInfo {
            section: stringify!($section),
            name: $name,
            param: stringify!($param),
            kind: FieldKind::Choice(<$type as Choice>::NAMES),
            range: FINITE,
            why: $why,
            access: Access::Choice {
                get: |p| p.$section.$param.name(),
                set: |p, name| {
                    <$type as Choice>::from_name(name)
                        .map(|value| p.$section.$param = value)
                        .is_some()
                },
            },
        }
    };
}

macro_rules! real {
    ($section:ident . $param:ident, $name:literal, $dim:ident, $range:expr, $why:expr) => {
        FieldInfo {
            section: stringify!($section),
            name: $name,
            param: stringify!($param),
            kind: FieldKind::Quantity(Dimension::$dim),
            range: $range,
            why: $why,
            access: Access::Real(|p| &mut p.$section.$param),
        }
    };
}

const MASS: &str = "a mass cannot be negative";
const SIZE: &str = "a size must be positive";
const TIME_CONSTANT: &str = "a time constant must be positive";
const COEFFICIENT: &str = "a loss coefficient cannot be negative (it would create energy)";
const CONDUCTANCE: &str = "the valve must pass flow when open";
const NOISE: &str = "a standard deviation or step cannot be negative (0 = off)";

/// Every field of a preset file, in file order (sections in the order of [`PlantParams`]).
#[rustfmt::skip]
pub static SCHEMA: &[FieldInfo] = &[
    real!(cylinder.piston_diameter_m, "piston_diameter", Length, POSITIVE, SIZE),
    real!(cylinder.rod_diameter_m, "rod_diameter", Length, NON_NEGATIVE, "a diameter cannot be negative"),
    real!(cylinder.stroke_m, "stroke", Length, POSITIVE, SIZE),
    real!(cylinder.end_stop_stiffness_n_per_m, "end_stop_stiffness", Stiffness, POSITIVE, "the end stop must push back"),
    real!(cylinder.end_stop_damping_n_s_per_m, "end_stop_damping", ViscousCoefficient, NON_NEGATIVE, COEFFICIENT),
    real!(load.platform_mass_kg, "platform_mass", Mass, NON_NEGATIVE, MASS),
    real!(load.added_mass_kg, "added_mass", Mass, NON_NEGATIVE, MASS),
    real!(load.gravity_m_per_s2, "gravity", Acceleration, FINITE, "must be a number"),
    choice!(friction.model, "model", FrictionModel, "the plant knows these friction models"),
    real!(friction.static_friction_n, "static_friction", Force, NON_NEGATIVE, COEFFICIENT),
    real!(friction.coulomb_friction_n, "coulomb_friction", Force, NON_NEGATIVE, COEFFICIENT),
    real!(friction.viscous_friction_n_s_per_m, "viscous_friction", ViscousCoefficient, NON_NEGATIVE, COEFFICIENT),
    real!(friction.stribeck_velocity_m_per_s, "stribeck_velocity", Velocity, POSITIVE, "it divides the velocity"),
    real!(friction.regularization_velocity_m_per_s, "regularization_velocity", Velocity, POSITIVE, "it divides the velocity"),
    real!(friction.retraction_scale, "retraction_scale", Dimensionless, NON_NEGATIVE, COEFFICIENT),
    real!(pump.max_displacement_m3_per_rev, "max_displacement", DisplacementPerRev, POSITIVE, "the pump must displace fluid"),
    real!(pump.shaft_speed_rpm, "shaft_speed", RotationalSpeed, NON_NEGATIVE, "the motor turns one way (0 = stopped)"),
    real!(pump.time_constant_s, "time_constant", Time, POSITIVE, TIME_CONSTANT),
    real!(pump.dead_zone_start_ma, "dead_zone_start", Current, NON_NEGATIVE, "a current magnitude cannot be negative"),
    real!(pump.full_displacement_current_ma, "full_displacement_current", Current, POSITIVE, "a current magnitude must be positive"),
    real!(pump.max_current_ma, "max_current", Current, POSITIVE, "a current magnitude must be positive"),
    real!(pump.cross_port_leakage_m3_per_s_pa, "cross_port_leakage", Conductance, NON_NEGATIVE, COEFFICIENT),
    real!(pump.flow_ripple_fraction, "flow_ripple_fraction", Dimensionless, UNIT_INTERVAL, "a fraction of the mean flow"),
    real!(pump.piston_count, "piston_count", Count, AT_LEAST_ONE, "a pump has at least one piston"),
    real!(fluid.bulk_modulus_pa, "bulk_modulus", Pressure, POSITIVE, "the fluid must resist compression"),
    real!(fluid.entrained_air_drop, "entrained_air_drop", Dimensionless, FRACTION_BELOW_ONE, "β(p) = β·(1 − r·…) must stay positive"),
    real!(fluid.entrained_air_pressure_scale_pa, "entrained_air_pressure_scale", Pressure, POSITIVE, "it divides the pressure"),
    real!(fluid.cavitation_pressure_pa, "cavitation_pressure", Pressure, SUB_ATMOSPHERIC, "a gauge floor between absolute vacuum and atmosphere"),
    real!(lines.volume_a_m3, "volume_a", Volume, POSITIVE, "a dead volume must be positive (it divides dp/dt)"),
    real!(lines.volume_b_m3, "volume_b", Volume, POSITIVE, "a dead volume must be positive (it divides dp/dt)"),
    real!(lines.external_leakage_m3_per_s_pa, "external_leakage", Conductance, NON_NEGATIVE, COEFFICIENT),
    real!(valves.charge_pressure_pa, "charge_pressure", Pressure, POSITIVE, "the charge pump holds a positive gauge pressure"),
    real!(valves.check_valve_conductance_m3_per_s_pa, "check_valve_conductance", Conductance, POSITIVE, CONDUCTANCE),
    real!(valves.check_valve_cracking_pressure_pa, "check_valve_cracking_pressure", Pressure, NON_NEGATIVE, "a spring cannot pull the valve open"),
    real!(valves.relief_pressure_pa, "relief_pressure", Pressure, POSITIVE, "a relief setting is a positive gauge pressure"),
    real!(valves.relief_conductance_m3_per_s_pa, "relief_conductance", Conductance, POSITIVE, CONDUCTANCE),
    choice!(valves.shuttle_model, "shuttle_model", ShuttleModel, "the plant knows these shuttle models"),
    real!(valves.shuttle_on_resistance_pa_s_per_m3, "shuttle_on_resistance", Resistance, POSITIVE, "it divides the pressure drop"),
    real!(valves.shuttle_time_constant_s, "shuttle_time_constant", Time, POSITIVE, TIME_CONSTANT),
    real!(valves.shuttle_full_shift_pressure_pa, "shuttle_full_shift_pressure", Pressure, POSITIVE, "it divides the pressure difference"),
    real!(valves.shuttle_overlap, "shuttle_overlap", Dimensionless, FRACTION_BELOW_ONE, "the ports must open before full travel"),
    choice!(valves.circuit, "circuit", CircuitKind, "the plant knows these circuits (thesis §2.2, §4.2)"),
    real!(valves.po_reference_pressure_pa, "po_reference_pressure", Pressure, POSITIVE, "a pilot reference is a positive gauge pressure"),
    real!(valves.po_pilot_area_ratio, "po_pilot_area_ratio", Dimensionless, POSITIVE, "it divides the line pressure"),
    real!(valves.po_on_resistance_pa_s_per_m3, "po_on_resistance", Resistance, POSITIVE, "it divides the pressure drop"),
    real!(valves.po_full_opening_pressure_pa, "po_full_opening_pressure", Pressure, POSITIVE, "it divides the pilot pressure"),
    real!(valves.flow_control_conductance_m3_per_s_pa, "flow_control_conductance", Conductance, NON_NEGATIVE, COEFFICIENT),
    real!(valves.flow_control_time_constant_s, "flow_control_time_constant", Time, POSITIVE, TIME_CONSTANT),
    real!(sensors.position_noise_m, "position_noise", Length, NON_NEGATIVE, NOISE),
    real!(sensors.position_resolution_m, "position_resolution", Length, NON_NEGATIVE, NOISE),
    real!(sensors.pressure_noise_pa, "pressure_noise", Pressure, NON_NEGATIVE, NOISE),
    real!(sensors.pressure_filter_cutoff_hz, "pressure_filter_cutoff", Frequency, POSITIVE, "a corner frequency must be positive"),
    real!(sensors.pressure_resolution_pa, "pressure_resolution", Pressure, NON_NEGATIVE, NOISE),
    real!(sensors.shaft_speed_noise_rpm, "shaft_speed_noise", RotationalSpeed, NON_NEGATIVE, NOISE),
    FieldInfo {
        section: "sensors",
        name: "delay_periods",
        param: "delay_periods",
        kind: FieldKind::Quantity(Dimension::Count),
        range: Range {
            min: Bound::Inclusive(0.0),
            max: Bound::Inclusive(crate::sensors::MAX_DELAY_PERIODS as f64),
        },
        why: "a delay is a whole number of periods, at most the files' limit (sensors::MAX_DELAY_PERIODS)",
        access: Access::Whole(|p| &mut p.sensors.delay_periods),
    },
];

/// The sections of a preset file, in order.
pub const SECTIONS: &[&str] = &[
    "cylinder", "load", "friction", "pump", "fluid", "lines", "valves", "sensors",
];

/// The schema entry of `section.name`, if any.
pub fn field(section: &str, name: &str) -> Option<&'static FieldInfo> {
    SCHEMA.iter().find(|f| f.section == section && f.name == name)
}

/// A [`PlantParams`] whose every number is zero: the blank that a full preset file fills.
/// Never returned to a caller: parsing fails unless every field was written.
pub(crate) fn blank() -> PlantParams {
    use crate::params::*;
    PlantParams {
        cylinder: CylinderParams {
            piston_diameter_m: 0.0,
            rod_diameter_m: 0.0,
            stroke_m: 0.0,
            end_stop_stiffness_n_per_m: 0.0,
            end_stop_damping_n_s_per_m: 0.0,
        },
        load: LoadParams {
            platform_mass_kg: 0.0,
            added_mass_kg: 0.0,
            gravity_m_per_s2: 0.0,
        },
        friction: FrictionParams {
            model: FrictionModel::Stiction,
            static_friction_n: 0.0,
            coulomb_friction_n: 0.0,
            viscous_friction_n_s_per_m: 0.0,
            stribeck_velocity_m_per_s: 0.0,
            regularization_velocity_m_per_s: 0.0,
            retraction_scale: 0.0,
        },
        pump: PumpParams {
            max_displacement_m3_per_rev: 0.0,
            shaft_speed_rpm: 0.0,
            time_constant_s: 0.0,
            dead_zone_start_ma: 0.0,
            full_displacement_current_ma: 0.0,
            max_current_ma: 0.0,
            cross_port_leakage_m3_per_s_pa: 0.0,
            flow_ripple_fraction: 0.0,
            piston_count: 0.0,
        },
        fluid: FluidParams {
            bulk_modulus_pa: 0.0,
            entrained_air_drop: 0.0,
            entrained_air_pressure_scale_pa: 0.0,
            cavitation_pressure_pa: 0.0,
        },
        lines: LineParams {
            volume_a_m3: 0.0,
            volume_b_m3: 0.0,
            external_leakage_m3_per_s_pa: 0.0,
        },
        valves: ValveParams {
            charge_pressure_pa: 0.0,
            check_valve_conductance_m3_per_s_pa: 0.0,
            check_valve_cracking_pressure_pa: 0.0,
            relief_pressure_pa: 0.0,
            relief_conductance_m3_per_s_pa: 0.0,
            shuttle_model: ShuttleModel::Spool,
            shuttle_on_resistance_pa_s_per_m3: 0.0,
            shuttle_time_constant_s: 0.0,
            shuttle_full_shift_pressure_pa: 0.0,
            shuttle_overlap: 0.0,
            circuit: CircuitKind::Shuttle,
            po_reference_pressure_pa: 0.0,
            po_pilot_area_ratio: 0.0,
            po_on_resistance_pa_s_per_m3: 0.0,
            po_full_opening_pressure_pa: 0.0,
            flow_control_conductance_m3_per_s_pa: 0.0,
            flow_control_time_constant_s: 0.0,
        },
        sensors: SensorParams {
            position_noise_m: 0.0,
            position_resolution_m: 0.0,
            pressure_noise_pa: 0.0,
            pressure_filter_cutoff_hz: 0.0,
            pressure_resolution_pa: 0.0,
            shaft_speed_noise_rpm: 0.0,
            delay_periods: 0,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_the_struct_fields_without_their_unit_suffix() {
        for f in SCHEMA {
            assert!(SECTIONS.contains(&f.section), "{}", f.path());
            assert!(
                f.param == f.name || f.param.starts_with(&format!("{}_", f.name)),
                "{} fills {}",
                f.path(),
                f.param
            );
            assert_eq!(
                field(f.section, f.name).map(|g| g.param),
                Some(f.param),
                "{} once",
                f.path()
            );
        }
    }

    #[test]
    fn every_accessor_writes_its_own_field() {
        // Writing a distinct value through each accessor and reading all back proves no two
        // entries share a field (a copy-paste error in the table).
        let mut p = blank();
        for (k, f) in SCHEMA.iter().enumerate() {
            match f.access {
                Access::Real(a) => *a(&mut p) = k as f64 + 1.0,
                Access::Whole(a) => *a(&mut p) = k as u32 + 1,
                Access::Choice { get, set } => {
                    let FieldKind::Choice(names) = f.kind else {
                        unreachable!()
                    };
                    let other = *names.iter().find(|n| **n != get(&p)).unwrap();
                    assert!(set(&mut p, other), "{}", f.path());
                }
            }
        }
        for (k, f) in SCHEMA.iter().enumerate() {
            if let Some(v) = f.get(&p) {
                assert_eq!(v, k as f64 + 1.0, "{}", f.path());
            }
        }
        assert_eq!(p.valves.shuttle_model, ShuttleModel::Ideal);
        assert_ne!(p.valves.circuit, CircuitKind::Shuttle);
        assert_eq!(p.friction.model, FrictionModel::Regularized);
    }

    #[test]
    fn ranges_describe_themselves() {
        assert_eq!(POSITIVE.describe("m"), "> 0 m");
        assert_eq!(NON_NEGATIVE.describe("kg"), "≥ 0 kg");
        assert_eq!(FRACTION_BELOW_ONE.describe("1"), "in [0, 1)");
        assert!(!POSITIVE.contains(0.0));
        assert!(!NON_NEGATIVE.contains(f64::INFINITY));
        assert!(!FINITE.contains(f64::NAN));
        assert!(FRACTION_BELOW_ONE.contains(0.0) && !FRACTION_BELOW_ONE.contains(1.0));
    }
}
