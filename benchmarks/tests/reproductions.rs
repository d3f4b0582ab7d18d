//! The thesis tables reproduced through the same code as `valveless reproduce` (DESIGN §6
//! targets). The thesis values are written here, independent of the crate's copy.

use valveless_bench::reproduce::reproduce;

/// Table 5.2 of the thesis (experiments without compensation): added mass [kg], pressure
/// oscillation, energetically efficient.
const THESIS_TABLE_5_2: [(f64, bool, bool); 8] = [
    (0.0, false, true),
    (20.4, false, true),
    (40.8, true, false),
    (61.2, true, false),
    (81.6, true, false),
    (102.0, true, false),
    (122.4, false, true),
    (142.8, false, true),
];

#[test]
fn table_5_2_matches_on_at_least_six_rows_including_the_anchors() {
    let r = reproduce("table-5.2", 1).unwrap();
    assert_eq!(r.rows.len(), THESIS_TABLE_5_2.len());
    let mut matched = 0;
    for (row, &(mass, oscillation, efficient)) in r.rows.iter().zip(&THESIS_TABLE_5_2) {
        assert_eq!(row.added_mass_kg, mass);
        let ok = row.oscillation == oscillation && row.efficient == efficient;
        println!(
            "{mass:>6.1} kg: ours ({}, {}) thesis ({oscillation}, {efficient}) {}",
            row.oscillation,
            row.efficient,
            if ok { "" } else { "MISMATCH" }
        );
        matched += usize::from(ok);
    }
    assert!(matched >= 6, "matched {matched} of 8");
    let row = |m: f64| r.rows.iter().find(|row| row.added_mass_kg == m).unwrap();
    assert!(
        row(61.2).oscillation && !row(61.2).efficient,
        "61.2 kg oscillates (Fig. 5.11)"
    );
    assert!(!row(0.0).oscillation && row(0.0).efficient, "0 kg is calm (Fig. 5.10)");
    assert!(
        !row(142.8).oscillation && row(142.8).efficient,
        "142.8 kg is calm (Fig. 5.12)"
    );
}

#[test]
fn table_5_3_matches_on_all_nine_rows() {
    // Table 5.3 (with compensation): no oscillation, energetically efficient, for every load.
    let masses = [0.0, 20.4, 40.8, 61.2, 68.2, 81.6, 102.0, 122.4, 142.8];
    let r = reproduce("table-5.3", 1).unwrap();
    assert_eq!(r.rows.iter().map(|row| row.added_mass_kg).collect::<Vec<_>>(), masses);
    for row in &r.rows {
        assert!(
            !row.oscillation && row.efficient,
            "{} kg: {:?}",
            row.added_mass_kg,
            row.details
        );
    }
}

#[test]
fn table_5_2_holds_for_other_noise_seeds() {
    // The verdicts are properties of the circuit, not of one noise realization.
    for seed in [2, 3] {
        let r = reproduce("table-5.2", seed).unwrap();
        assert!(r.matched() >= 6, "seed {seed}: matched {}", r.matched());
        let r = reproduce("table-5.3", seed).unwrap();
        assert_eq!(r.matched(), 9, "seed {seed}");
    }
}
