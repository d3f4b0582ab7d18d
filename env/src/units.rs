//! Units of the quantities written in preset and scenario files.
//!
//! The thesis quotes the test-bed in US units (piston 1.5 in, charge 150 psi, Ch. 5.1) and its
//! simulation in SI (Table 3.1); the data sheets use bar, cm³/rev and mA. Files keep the numbers
//! as their sources print them, each with its unit, and this module converts them once, where the
//! file is read, to the unit the crate stores (the suffix of the field name, STYLE "SI inside"):
//! SI for everything except rotational speed (`_rpm`) and coil current (`_ma`), which the thesis
//! and the pump's data sheet give in rpm and mA (Fig. 7.2: i_a = 630 mA, i_b = 1650 mA).
//!
//! Every unit is a pure factor: `stored = value · factor`. There are no offset units (°C) and
//! all pressures are gauge, so `psi` means psig. Symbols are matched exactly (case matters:
//! `mA` is not `MA`), in ASCII (`m3`, `N*s/m`) with a few spellings as the thesis prints them
//! (`m3/(Pa*s)`, `N/(m/s)`, `µm`).
//!
//! Exact factors: 1 in = 0.0254 m, 1 lb = 0.45359237 kg, 1 lbf = 4.4482216152605 N,
//! 1 psi = 6894.757293168 Pa, 1 US gal = 3.785411784e-3 m³.
//!
//! ```
//! use valveless_env::units::{to_si, Dimension};
//! assert_eq!(to_si(Dimension::Pressure, 150.0, "psi"), Some(150.0 * 6894.757293168));
//! let piston_m = to_si(Dimension::Length, 1.5, "in").unwrap(); // Ch. 5.1
//! assert!((piston_m - 3.81e-2).abs() < 1e-15); // Table 3.1's D1
//! assert_eq!(to_si(Dimension::Length, 1.5, "psi"), None);
//! ```

/// Pascal per psi (pound-force per square inch), exact by definition of lbf and in.
pub const PA_PER_PSI: f64 = 6894.757293168;
/// Metre per inch, exact.
pub const M_PER_IN: f64 = 0.0254;
/// Newton per pound-force, exact.
pub const N_PER_LBF: f64 = 4.4482216152605;
/// Kilogram per pound (avoirdupois), exact.
pub const KG_PER_LB: f64 = 0.45359237;
/// Cubic metre per US gallon, exact.
pub const M3_PER_US_GAL: f64 = 3.785411784e-3;

/// The physical dimension of a quantity in a file; it decides which units are accepted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Dimension {
    /// Length [m].
    Length,
    /// Area [m²].
    Area,
    /// Volume [m³].
    Volume,
    /// Mass [kg].
    Mass,
    /// Force [N].
    Force,
    /// Gauge pressure [Pa].
    Pressure,
    /// Time [s].
    Time,
    /// Frequency [Hz].
    Frequency,
    /// Velocity [m/s].
    Velocity,
    /// Acceleration [m/s²].
    Acceleration,
    /// Volumetric flow [m³/s].
    Flow,
    /// Pump displacement per shaft revolution [m³/rev].
    DisplacementPerRev,
    /// Flow conductance, flow per pressure [m³/(s·Pa)] (leakage, valve gains).
    Conductance,
    /// Flow resistance, pressure per flow [Pa·s/m³] (R_on of Eq. 4.5).
    Resistance,
    /// Viscous friction or damping coefficient [N·s/m].
    ViscousCoefficient,
    /// Stiffness [N/m].
    Stiffness,
    /// Shaft speed, stored in rpm (the thesis' unit, `_rpm` fields).
    RotationalSpeed,
    /// Coil current, stored in mA (Fig. 7.2's unit, `_ma` fields).
    Current,
    /// A ratio or factor [-].
    Dimensionless,
    /// A whole number of things (pistons, control periods) [-].
    Count,
}

/// Builds the (symbols, factors) pair of one dimension from a single list, so the two can
/// never disagree in length or order.
macro_rules! unit_table {
    ($($symbol:literal => $factor:expr),+ $(,)?) => {{
        const SYMBOLS: &[&str] = &[$($symbol),+];
        const FACTORS: &[f64] = &[$($factor),+];
        (SYMBOLS, FACTORS)
    }};
}

impl Dimension {
    /// Every dimension, in declaration order.
    pub const ALL: [Dimension; 20] = [
        Dimension::Length,
        Dimension::Area,
        Dimension::Volume,
        Dimension::Mass,
        Dimension::Force,
        Dimension::Pressure,
        Dimension::Time,
        Dimension::Frequency,
        Dimension::Velocity,
        Dimension::Acceleration,
        Dimension::Flow,
        Dimension::DisplacementPerRev,
        Dimension::Conductance,
        Dimension::Resistance,
        Dimension::ViscousCoefficient,
        Dimension::Stiffness,
        Dimension::RotationalSpeed,
        Dimension::Current,
        Dimension::Dimensionless,
        Dimension::Count,
    ];

    /// A lowercase name for messages and docs ("pressure", "displacement per revolution").
    pub fn name(self) -> &'static str {
        match self {
            Dimension::Length => "length",
            Dimension::Area => "area",
            Dimension::Volume => "volume",
            Dimension::Mass => "mass",
            Dimension::Force => "force",
            Dimension::Pressure => "pressure",
            Dimension::Time => "time",
            Dimension::Frequency => "frequency",
            Dimension::Velocity => "velocity",
            Dimension::Acceleration => "acceleration",
            Dimension::Flow => "flow",
            Dimension::DisplacementPerRev => "displacement per revolution",
            Dimension::Conductance => "flow conductance",
            Dimension::Resistance => "flow resistance",
            Dimension::ViscousCoefficient => "viscous coefficient",
            Dimension::Stiffness => "stiffness",
            Dimension::RotationalSpeed => "rotational speed",
            Dimension::Current => "current",
            Dimension::Dimensionless => "dimensionless",
            Dimension::Count => "count",
        }
    }

    /// The unit values are stored in (factor 1): the unit suffix of the field names.
    pub fn base_unit(self) -> &'static str {
        self.table().0[0]
    }

    /// Accepted unit symbols and their factors to the base unit, base unit first.
    fn table(self) -> (&'static [&'static str], &'static [f64]) {
        match self {
            Dimension::Length => unit_table! {
                "m" => 1.0, "mm" => 1e-3, "cm" => 1e-2, "um" => 1e-6, "µm" => 1e-6,
                "in" => M_PER_IN, "ft" => 12.0 * M_PER_IN,
            },
            Dimension::Area => unit_table! {
                "m2" => 1.0, "cm2" => 1e-4, "mm2" => 1e-6, "in2" => M_PER_IN * M_PER_IN,
            },
            Dimension::Volume => unit_table! {
                "m3" => 1.0, "L" => 1e-3, "cm3" => 1e-6, "mL" => 1e-6, "mm3" => 1e-9,
                "in3" => M_PER_IN * M_PER_IN * M_PER_IN, "gal" => M3_PER_US_GAL,
            },
            Dimension::Mass => unit_table! { "kg" => 1.0, "g" => 1e-3, "lb" => KG_PER_LB },
            Dimension::Force => unit_table! { "N" => 1.0, "kN" => 1e3, "lbf" => N_PER_LBF },
            Dimension::Pressure => unit_table! {
                "Pa" => 1.0, "kPa" => 1e3, "MPa" => 1e6, "bar" => 1e5, "psi" => PA_PER_PSI,
            },
            Dimension::Time => unit_table! { "s" => 1.0, "ms" => 1e-3, "min" => 60.0 },
            Dimension::Frequency => unit_table! { "Hz" => 1.0, "kHz" => 1e3 },
            Dimension::Velocity => unit_table! {
                "m/s" => 1.0, "mm/s" => 1e-3, "in/s" => M_PER_IN,
            },
            Dimension::Acceleration => unit_table! { "m/s2" => 1.0 },
            Dimension::Flow => unit_table! {
                "m3/s" => 1.0, "L/min" => 1e-3 / 60.0, "L/s" => 1e-3,
                "gpm" => M3_PER_US_GAL / 60.0,
            },
            Dimension::DisplacementPerRev => unit_table! {
                "m3/rev" => 1.0, "cm3/rev" => 1e-6, "cc/rev" => 1e-6,
                "in3/rev" => M_PER_IN * M_PER_IN * M_PER_IN,
            },
            Dimension::Conductance => unit_table! {
                "m3/(s*Pa)" => 1.0, "m3/(s·Pa)" => 1.0, "m3/(Pa*s)" => 1.0,
                "(L/min)/bar" => 1e-3 / 60.0 / 1e5,
            },
            Dimension::Resistance => unit_table! {
                "Pa*s/m3" => 1.0, "Pa·s/m3" => 1.0, "bar/(L/min)" => 1e5 * 60.0 / 1e-3,
            },
            Dimension::ViscousCoefficient => unit_table! {
                "N*s/m" => 1.0, "N·s/m" => 1.0, "N/(m/s)" => 1.0,
            },
            Dimension::Stiffness => unit_table! { "N/m" => 1.0, "N/mm" => 1e3, "kN/mm" => 1e6 },
            Dimension::RotationalSpeed => unit_table! {
                "rpm" => 1.0, "rev/s" => 60.0, "rad/s" => 60.0 / std::f64::consts::TAU,
            },
            Dimension::Current => unit_table! { "mA" => 1.0, "A" => 1e3 },
            Dimension::Dimensionless => unit_table! { "1" => 1.0, "-" => 1.0, "%" => 1e-2 },
            Dimension::Count => unit_table! { "1" => 1.0, "-" => 1.0, "count" => 1.0 },
        }
    }
}

/// The unit symbols accepted for `dimension`, base unit first.
pub fn accepted_units(dimension: Dimension) -> &'static [&'static str] {
    dimension.table().0
}

/// The factor from `unit` to the base unit of `dimension`, or `None` if the unit is not one of
/// [`accepted_units`]`(dimension)`.
pub fn factor(dimension: Dimension, unit: &str) -> Option<f64> {
    let (symbols, factors) = dimension.table();
    symbols.iter().position(|s| *s == unit).map(|k| factors[k])
}

/// Converts `value` given in `unit` to the stored unit of `dimension` (SI, or rpm and mA, see
/// the module doc); `None` if the unit does not measure that dimension.
pub fn to_si(dimension: Dimension, value: f64, unit: &str) -> Option<f64> {
    factor(dimension, unit).map(|f| value * f)
}

/// Converts a stored value of `dimension` to `unit` (the inverse of [`to_si`]), e.g. to print a
/// charge pressure in psi.
pub fn from_si(dimension: Dimension, value: f64, unit: &str) -> Option<f64> {
    factor(dimension, unit).map(|f| value / f)
}

/// The dimensions in which `unit` is accepted (a unit such as `"1"` is shared by several); used
/// for the hint of a wrong-unit message.
pub fn dimensions_of(unit: &str) -> Vec<Dimension> {
    Dimension::ALL
        .into_iter()
        .filter(|d| factor(*d, unit).is_some())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs().max(1e-300)
    }

    #[test]
    fn testbed_quantities_convert_as_the_thesis_quotes_them() {
        // Ch. 5.1: piston 1.5 in = 3.81e-2 m (Table 3.1's D1), charge 150 psi, relief 1500 psi.
        assert!(close(to_si(Dimension::Length, 1.5, "in").unwrap(), 3.81e-2));
        assert!(close(to_si(Dimension::Length, 20.0, "in").unwrap(), 0.508));
        assert!(close(
            to_si(Dimension::Pressure, 150.0, "psi").unwrap(),
            1_034_213.593_975_2
        ));
        assert!(close(
            to_si(Dimension::Pressure, 1500.0, "psi").unwrap(),
            10_342_135.939_752
        ));
        // Table 5.1: H1-045, 45 cm³/rev.
        assert!(close(
            to_si(Dimension::DisplacementPerRev, 45.0, "cm3/rev").unwrap(),
            45e-6
        ));
        assert!(close(
            to_si(Dimension::DisplacementPerRev, 1.0, "in3/rev").unwrap(),
            1.6387064e-5
        ));
        assert!(close(to_si(Dimension::Pressure, 2.0, "bar").unwrap(), 2e5));
        assert!(close(to_si(Dimension::Pressure, 0.5, "MPa").unwrap(), 5e5));
        assert!(close(to_si(Dimension::Flow, 60.0, "L/min").unwrap(), 1e-3));
        assert!(close(to_si(Dimension::Flow, 40.0, "gpm").unwrap(), 2.523_607_856e-3));
    }

    #[test]
    fn current_and_speed_keep_the_thesis_units() {
        assert_eq!(to_si(Dimension::Current, 1.65, "A"), Some(1650.0));
        assert_eq!(to_si(Dimension::Current, 630.0, "mA"), Some(630.0));
        assert_eq!(to_si(Dimension::RotationalSpeed, 20.0, "rev/s"), Some(1200.0));
        assert!(close(
            to_si(Dimension::RotationalSpeed, std::f64::consts::TAU, "rad/s").unwrap(),
            60.0
        ));
        assert_eq!(Dimension::Current.base_unit(), "mA");
        assert_eq!(Dimension::RotationalSpeed.base_unit(), "rpm");
    }

    #[test]
    fn a_unit_of_another_dimension_is_rejected() {
        assert_eq!(to_si(Dimension::Length, 1.0, "psi"), None);
        assert_eq!(
            to_si(Dimension::Pressure, 1.0, "PSI"),
            None,
            "symbols are case sensitive"
        );
        assert_eq!(to_si(Dimension::Current, 1.0, "MA"), None);
        assert_eq!(to_si(Dimension::Volume, 1.0, "cm3/rev"), None);
        assert_eq!(dimensions_of("psi"), vec![Dimension::Pressure]);
        assert!(dimensions_of("1").contains(&Dimension::Count));
    }

    #[test]
    fn every_table_starts_with_its_base_unit_and_has_unique_symbols() {
        for d in Dimension::ALL {
            let (symbols, factors) = d.table();
            assert_eq!(symbols.len(), factors.len(), "{d:?}");
            assert_eq!(factors[0], 1.0, "{d:?}: the first unit is the stored one");
            assert!(factors.iter().all(|f| f.is_finite() && *f > 0.0), "{d:?}");
            for (k, s) in symbols.iter().enumerate() {
                assert!(!symbols[k + 1..].contains(s), "{d:?}: `{s}` twice");
            }
            assert_eq!(accepted_units(d)[0], d.base_unit());
        }
    }

    #[test]
    fn from_si_inverts_to_si() {
        for d in Dimension::ALL {
            for unit in accepted_units(d) {
                let si = to_si(d, 3.7, unit).unwrap();
                assert!(close(from_si(d, si, unit).unwrap(), 3.7), "{d:?} {unit}");
            }
        }
    }
}
