//! The numbers printed in the paper (`shared/reference/icd-net-paper.tex`), so every table can
//! show them beside ours. Sequence order is the paper's (ind_frw_6, ind_frw_3, ind_frw_9).
//! The "Average" rows are the paper's own; they are the means of its per-sequence rows (the
//! improvement averages are means of the per-sequence percentages), which the tests of
//! [`crate::report::tables`] re-derive.

/// The paper's test sequences: (full UZH-FPV name, the paper's abbreviation).
pub const TEST_SEQUENCES: [(&str, &str); 3] = [
    ("indoor_forward_6", "ind_frw_6"),
    ("indoor_forward_3", "ind_frw_3"),
    ("indoor_forward_9", "ind_frw_9"),
];

/// The paper's abbreviation of a sequence name, if it is one of its test sequences.
pub fn short_name(sequence: &str) -> Option<&'static str> {
    TEST_SEQUENCES
        .iter()
        .find(|(full, short)| *full == sequence || *short == sequence)
        .map(|(_, s)| *s)
}

/// One row of Table I (metres): MAE x/y/z, MedAE x/y/z, overall MAE, overall MedAE.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperTable1Row {
    pub sequence: &'static str,
    pub mae: [f64; 3],
    pub medae: [f64; 3],
    pub mae_3d: f64,
    pub medae_3d: f64,
}

/// Table I, "ICD-Net displacement prediction errors across test sequences".
pub const TABLE1: [PaperTable1Row; 3] = [
    PaperTable1Row {
        sequence: "indoor_forward_6",
        mae: [2.90, 1.31, 0.44],
        medae: [1.32, 0.74, 0.31],
        mae_3d: 3.47,
        medae_3d: 1.85,
    },
    PaperTable1Row {
        sequence: "indoor_forward_3",
        mae: [3.04, 1.14, 0.57],
        medae: [1.75, 1.14, 0.53],
        mae_3d: 3.55,
        medae_3d: 2.48,
    },
    PaperTable1Row {
        sequence: "indoor_forward_9",
        mae: [1.53, 0.95, 0.68],
        medae: [1.18, 0.78, 0.89],
        mae_3d: 2.16,
        medae_3d: 1.99,
    },
];

/// Table I "Average" row as printed.
pub const TABLE1_AVERAGE: PaperTable1Row = PaperTable1Row {
    sequence: "Average",
    mae: [2.49, 1.13, 0.56],
    medae: [1.42, 0.89, 0.58],
    mae_3d: 3.06,
    medae_3d: 2.11,
};

/// One row of Tables II/III: APE max/mean \[m\] of baseline and ICD, improvement \[%\].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperApeRow {
    pub sequence: &'static str,
    pub baseline_max: f64,
    pub baseline_mean: f64,
    pub icd_max: f64,
    pub icd_mean: f64,
    pub improvement_max_pct: f64,
    pub improvement_mean_pct: f64,
}

/// Table II, "VINS-Fusion APE performance evaluation results".
pub const TABLE2: [PaperApeRow; 3] = [
    PaperApeRow {
        sequence: "indoor_forward_6",
        baseline_max: 10.73,
        baseline_mean: 5.30,
        icd_max: 3.70,
        icd_mean: 1.70,
        improvement_max_pct: 65.5,
        improvement_mean_pct: 67.9,
    },
    PaperApeRow {
        sequence: "indoor_forward_3",
        baseline_max: 8.52,
        baseline_mean: 3.11,
        icd_max: 3.68,
        icd_mean: 1.98,
        improvement_max_pct: 56.8,
        improvement_mean_pct: 36.3,
    },
    PaperApeRow {
        sequence: "indoor_forward_9",
        baseline_max: 9.55,
        baseline_mean: 5.35,
        icd_max: 8.67,
        icd_mean: 4.69,
        improvement_max_pct: 9.2,
        improvement_mean_pct: 12.3,
    },
];

/// Table II "Average" row as printed.
pub const TABLE2_AVERAGE: PaperApeRow = PaperApeRow {
    sequence: "Average",
    baseline_max: 9.6,
    baseline_mean: 4.59,
    icd_max: 5.35,
    icd_mean: 2.79,
    improvement_max_pct: 43.83,
    improvement_mean_pct: 38.83,
};

/// Table III, "VINS-Fusion APE performance on camera inconsistency bags" (4–7 s of black frames).
pub const TABLE3: [PaperApeRow; 3] = [
    PaperApeRow {
        sequence: "indoor_forward_6",
        baseline_max: 14.95,
        baseline_mean: 9.45,
        icd_max: 11.43,
        icd_mean: 6.78,
        improvement_max_pct: 23.5,
        improvement_mean_pct: 28.2,
    },
    PaperApeRow {
        sequence: "indoor_forward_3",
        baseline_max: 311.95,
        baseline_mean: 190.29,
        icd_max: 5.95,
        icd_mean: 3.12,
        improvement_max_pct: 98.0,
        improvement_mean_pct: 98.3,
    },
    PaperApeRow {
        sequence: "indoor_forward_9",
        baseline_max: 42.65,
        baseline_mean: 19.19,
        icd_max: 14.19,
        icd_mean: 8.57,
        improvement_max_pct: 66.7,
        improvement_mean_pct: 55.3,
    },
];

/// Table III "Average" row as printed.
pub const TABLE3_AVERAGE: PaperApeRow = PaperApeRow {
    sequence: "Average",
    baseline_max: 123.18,
    baseline_mean: 72.98,
    icd_max: 10.52,
    icd_mean: 6.16,
    improvement_max_pct: 62.7,
    improvement_mean_pct: 60.6,
};
