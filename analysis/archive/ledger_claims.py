"""The claims ledger's data: every claim of the paper, where it is in the .tex, what it rests on, which check.

Only the sentence (quoted exactly from ``failure_or_drift.tex``; ``tests/test_ledger.py`` checks each quote
exists there) and the paper's own value are typed here. Numeric claims take their published value from
``analysis.archive.published_values`` (the one place those are typed); the checks are in ``analysis.archive.ledger`` and
every verdict is computed there from data.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class ClaimType(str, Enum):
    """What kind of statement a claim is."""

    NUMERIC = "numeric"          # a number or count printed in the text
    COMPARATIVE = "comparative"  # an ordering between trackers, conditions or values
    QUALITATIVE = "qualitative"  # a conclusion stated in words


@dataclass(frozen=True)
class LedgerClaim:
    """One claim: where it is, what it says, what it rests on and which check decides it."""

    claim_id: str
    section: str
    quote: str          # exact text of the .tex (whitespace-normalised)
    type: ClaimType
    data: str           # the evidence the claim rests on
    check: str          # key of analysis.archive.ledger.CHECKS
    published: str = ""  # the paper's value in words, for claims without a PublishedValue
    archived_only: bool = False  # rests on archived metrics without ground truth here (4Seasons 3/4/6)


N, C, Q = ClaimType.NUMERIC, ClaimType.COMPARATIVE, ClaimType.QUALITATIVE
_RT = "run table (archive runs re-evaluated with evo)"
_PAIRED = "paired DPVO/DROID-SLAM settings (run table)"
_REAL = "4Seasons neighbourhoods 3/4/6: archived summary.csv metrics (no ground truth here) and compound runs"
_SPEAR = "severity curves of geometry-aware and compound runs (run table)"

# Numeric claims with a PublishedValue: claim id -> (section, quote, type, data, archived only).
PUBLISHED_QUOTES: dict[str, tuple[str, str, ClaimType, str, bool]] = {
    "clean_valid_orb": ("4.1", "ORB-SLAM2, DPVO, and DROID-SLAM each return an evaluable trajectory on all 11 sequences", N, _RT, False),
    "clean_valid_dpvo": ("4.1", "ORB-SLAM2, DPVO, and DROID-SLAM each return an evaluable trajectory on all 11 sequences", N, _RT, False),
    "clean_valid_droid": ("4.1", "ORB-SLAM2, DPVO, and DROID-SLAM each return an evaluable trajectory on all 11 sequences", N, _RT, False),
    "clean_median_orb": ("4.1", r"ORB-SLAM2 has the lowest median conditional APE (\SI{8.2}{m})", N, _RT, False),
    "clean_max_orb": ("4.1", r"but reaches \SI{518.0}{m} on sequence 01", N, _RT, False),
    "clean_max_orb_sequence": ("4.1", r"but reaches \SI{518.0}{m} on sequence 01", N, _RT, False),
    "clean_median_dpvo": ("4.1", r"DPVO and DROID-SLAM have median APEs of \SI{64.9}{m} and \SI{82.0}{m}", N, _RT, False),
    "clean_median_droid": ("4.1", r"DPVO and DROID-SLAM have median APEs of \SI{64.9}{m} and \SI{82.0}{m}", N, _RT, False),
    "clean_orb_lowest_median": ("4.1", "ORB-SLAM2 has the lowest median conditional APE", C, _RT, False),
    "clean_dpvo_better_01": ("4.1", "DPVO is substantially better on sequence 01", C, _RT, False),
    "clean_droid_better_08": ("4.1", "whereas DROID-SLAM is better on sequence 08", C, _RT, False),
    "learned_all_valid_synthetic": ("4.1", "DPVO and DROID-SLAM return an evaluable trajectory for every archived synthetic attempt", Q, _RT, False),
    "orb_valid_image_space": ("4.1", "ORB-SLAM2 is valid in 37 of 63 image-space attempts", N, _RT, False),
    "orb_valid_geometry_aware": ("4.1", "15 of 23 geometry-aware attempts", N, _RT, False),
    "orb_valid_compound": ("4.1", "and 10 of 15 compound attempts", N, _RT, False),
    "orb_empty_image_space": ("4.1", "The image-space archive contains 25 empty ORB-SLAM2 trajectories", N, _RT, False),
    "orb_sync_failure_image_space": ("4.1", "and one synchronization failure", N, _RT, False),
    "orb_never_valid_image_space": ("4.1", "Gaussian noise, impulse noise, and snow produce no evaluable ORB-SLAM2 trajectory at any recorded severity", Q, _RT, False),
    "wins_image_space": ("4.2", "Among the 43 paired image-space settings with complete learned-method results, DPVO has lower APE in 30", N, _PAIRED, False),
    "image_space_dpvo_every_severity": ("4.2", "Brightness and contrast favor DPVO at every tested severity", C, _PAIRED, False),
    "wins_geometry_aware": ("4.2", "DROID-SLAM has lower APE in all 33 paired settings", N, _PAIRED, False),
    "wins_compound": ("4.2", "DROID-SLAM has lower APE in 14 of 15 settings", N, _PAIRED, False),
    "reversal_compound": ("4.2", "with fog and contrast at severity 5 as the only reversal", C, _PAIRED, False),
    "rho_dpvo_low_light": ("4.3", r"For DPVO, low light and brightness with contrast have identical severity ordering ($\rho=1.00$)", N, _SPEAR, False),
    "rho_dpvo_rain": ("4.3", r"while rain and rain with contrast are almost unrelated ($\rho=-0.10$)", N, _SPEAR, False),
    "rho_dpvo_fog": ("4.3", r"with $\rho=0.90$ for DPVO and $\rho=-0.20$ for DROID-SLAM", N, _SPEAR, False),
    "rho_droid_low_light": ("4.3", r"whereas its low-illumination curves do not ($\rho=-0.10$)", N, _SPEAR, False),
    "rho_droid_rain": ("4.3", r"its rain curves correlate strongly ($\rho=0.80$)", N, _SPEAR, False),
    "rho_droid_fog": ("4.3", r"with $\rho=0.90$ for DPVO and $\rho=-0.20$ for DROID-SLAM", N, _SPEAR, False),
    "rain_droid_s1": ("4.3", r"DROID-SLAM APE decreases from \SI{111.9}{m} at severity 1", N, _RT, False),
    "rain_droid_s5": ("4.3", r"to \SI{87.9}{m} at severity 5", N, _RT, False),
    "rain_dpvo_min": ("4.3", r"while DPVO remains between \SI{125.5}{m} and \SI{129.2}{m}", N, _RT, False),
    "rain_dpvo_max": ("4.3", r"while DPVO remains between \SI{125.5}{m} and \SI{129.2}{m}", N, _RT, False),
    "margin_rain_contrast": ("4.4", r"DROID-SLAM is better by \SI{17.96}{m} for rain with contrast averaged over severities", N, _PAIRED, False),
    "margin_rainy": ("4.4", r"by \SI{16.40}{m} on the real rainy sequence", N, _REAL, True),
    "margin_fog_contrast": ("4.4", r"with margins of \SI{2.27}{m} and \SI{5.15}{m}, respectively", N, _PAIRED, False),
    "margin_winter": ("4.4", r"with margins of \SI{2.27}{m} and \SI{5.15}{m}, respectively", N, _REAL, True),
    "margin_brightness_contrast": ("4.4", r"Brightness with contrast favors DROID-SLAM by \SI{5.51}{m}", N, _PAIRED, False),
    "margin_evening": ("4.4", r"but the real cloudy evening favors DPVO by \SI{10.85}{m}", N, _REAL, True),
    "transfer_same_sign": ("4.4", "The transfer result is therefore two out of three adverse conditions", N, _REAL, True),
}

# Claims without a PublishedValue (the check knows what the sentence asserts).
OTHER_CLAIMS: tuple[LedgerClaim, ...] = (
    # design and archive
    LedgerClaim("design_variants", "1 Introduction / 3.1", "The complete synthetic collection therefore contains 65 image-space, 35 geometry-aware, and 15 compound sequence variants",
                N, "design grid of the run table (every cell, MISSING included)", "design_variants", "115 = 65 / 35 / 15"),
    LedgerClaim("design_families", "3.1", "The image-space branch contains 13 transformations from the imagecorruptions package",
                N, "design grid of the run table", "design_families", "13 image-space, 7 geometry-aware, 3 compound families"),
    LedgerClaim("clean_sequences", "3.1", "The clean baseline contains the eleven KITTI", N, "design grid of the run table",
                "clean_sequences", "11"),
    LedgerClaim("fourseasons_sequences", "1 Introduction", "Four 4Seasons~\\cite{wenzel2021fourseasons} sequences provide reference, rain, winter or fog-like, and evening conditions",
                N, "design grid of the run table", "fourseasons_sequences", "4"),
    LedgerClaim("executions", "3.2", "The archive contains more than 350 executions", N,
                "run folders and trajectory files in the archive (run table)", "executions", "> 350"),
    LedgerClaim("hardware", "3.2", "ORB-SLAM2 is executed on CPU; DPVO and DROID-SLAM use NVIDIA A100 or H100 GPUs", Q,
                "every run's archived stdout (system_output_00000.txt)", "hardware", "CPU / A100 or H100"),
    LedgerClaim("one_execution", "5 Limitations", "one archived execution per condition", Q,
                "archive layout: run folders and experiment-log rows per design cell", "one_execution", "1 per cell"),
    LedgerClaim("subsampled", "3.3", "Some archived corruption sequences are also subsampled", Q,
                "frame lists given to the trackers (rgb_exp.txt) vs the ground truth's frames (stamp audit)", "subsampled",
                "some subsampled"),
    LedgerClaim("valid_rate_definition", "3.3", "The valid-run rate is the mean of $V_r$ over archived attempts", N,
                "ORB-SLAM2 geometry-aware runs: archived trajectories and the crashed runs' logs", "valid_rate_definition",
                "15/23 under its own definition"),
    # failure vs drift
    LedgerClaim("abstract_drift", "Abstract", "learned trackers largely replace catastrophic loss with sustained, and sometimes severe, drift",
                Q, _RT, "learned_drift", "learned valid everywhere, ORB-SLAM2 not, learned APE often > 100 m"),
    LedgerClaim("contribution_1_failure_vs_drift", "1 Introduction", "ORB-SLAM2 often fails by returning no evaluable trajectory, whereas both learned systems continue in every archived synthetic attempt",
                Q, _RT, "learned_drift", "ORB-SLAM2 fails, learned continue"),
    LedgerClaim("exceeds_100m", "4.1", r"their aligned APE frequently exceeds \SI{100}{m} under geometry-aware and compound effects",
                N, _RT, "exceeds_100m", "frequently > 100 m"),
    LedgerClaim("brightness_jpeg", "4.1", "brightness and JPEG compression are substantially less destructive", C, _RT,
                "brightness_jpeg", "ORB-SLAM2 valid far more often than the branch"),
    LedgerClaim("fig1_caption", "Fig. 1 caption", "under synthetic corruption, ORB-SLAM2 frequently returns no evaluable trajectory, while DPVO and DROID-SLAM remain valid in every archived attempt",
                Q, _RT, "learned_drift", "ORB-SLAM2 fails, learned continue"),
    LedgerClaim("clean_no_stable_order", "4.1", "Yet clean input does not produce a stable accuracy ordering", C, _RT,
                "clean_no_stable_order", "the better learned tracker changes with the route"),
    LedgerClaim("box1", "Result box 1", "All three systems return evaluable trajectories on clean KITTI, although their errors vary strongly by route",
                Q, _RT, "box1", "11/11 each; max/min clean APE > 10x"),
    LedgerClaim("box1_corruption", "Result box 1", "Under corruption, ORB-SLAM2 often fails explicitly, whereas DPVO and DROID-SLAM remain active and can accumulate substantial drift",
                Q, _RT, "learned_drift", "ORB-SLAM2 fails, learned continue"),
    LedgerClaim("discussion_empty_noise_snow", "6 Discussion", "The frequent empty trajectories under noise and snow", Q, _RT,
                "empty_noise_snow", "most noise and snow runs empty"),
    LedgerClaim("conclusion_failure_vs_drift", "7 Conclusion", "ORB-SLAM2 frequently fails by returning no evaluable trajectory, while DPVO and DROID-SLAM continue producing poses and instead accumulate drift",
                Q, _RT, "learned_drift", "ORB-SLAM2 fails, learned continue"),
    # fidelity changes selection
    LedgerClaim("abstract_ordering", "Abstract", "the apparent ordering of the learned systems changes with the physical fidelity of the corruption",
                Q, _PAIRED, "ordering_changes", "image-space winner differs from geometry-aware winner"),
    LedgerClaim("intro_wins", "1 Introduction", "DPVO has lower APE in 30 of 43 paired image-space settings, while DROID-SLAM has lower APE in all 33 paired geometry-aware settings and 14 of 15 compound settings",
                N, _PAIRED, "win_triple", "30/43, 33/33, 14/15"),
    LedgerClaim("intro_wrong_architecture", "1 Introduction", "A benchmark constructed only from convenient image transformations can therefore recommend the wrong architecture",
                Q, _PAIRED, "ordering_changes", "image-space winner differs from geometry-aware winner"),
    LedgerClaim("contribution_3", "1 Introduction (contributions)", "evidence that corruption fidelity changes tracker selection",
                Q, _PAIRED, "ordering_changes", "image-space winner differs from geometry-aware winner"),
    LedgerClaim("reversal_systematic", "4.2", "It does, and the reversal is systematic", Q, _PAIRED, "reversal_systematic",
                "most image-space families favor DPVO, every geometry-aware family DROID-SLAM"),
    LedgerClaim("would_select_dpvo", "4.2", "A benchmark restricted to these inexpensive global transformations would therefore select DPVO",
                C, _PAIRED, "would_select_dpvo", "brightness and contrast favor DPVO"),
    LedgerClaim("fig2_caption", "Fig. 2 caption", "DPVO has lower APE in 30/43 image-space settings, whereas DROID-SLAM has lower APE in 33/33 geometry-aware settings and 14/15 compound settings",
                N, _PAIRED, "win_triple", "30/43, 33/33, 14/15"),
    LedgerClaim("box2", "Result box 2", "The image-space study mostly favors DPVO, while every paired geometry-aware setting and 14 of 15 compound settings favor DROID-SLAM",
                Q, _PAIRED, "box2", "image-space majority DPVO; 33/33 and 14/15 DROID-SLAM"),
    LedgerClaim("discussion_reversal", "6 Discussion", "The reversal of the preferred learned tracker across different proxy layers shows that no single image-space corruption score can represent robustness in general",
                Q, _PAIRED, "ordering_changes", "image-space winner differs from geometry-aware winner"),
    LedgerClaim("discussion_droid_geometry", "6 Discussion", "This design is consistent with DROID-SLAM obtaining lower APE across the available geometry-aware comparisons and in 14 of the 15 compound settings",
                N, _PAIRED, "droid_geometry_compound", "33/33 and 14/15"),
    LedgerClaim("conclusion_mostly_dpvo", "7 Conclusion", "image-space effects mostly favor DPVO, whereas geometry-aware and compound effects strongly favor DROID-SLAM",
                Q, _PAIRED, "box2", "image-space majority DPVO; geometry-aware and compound DROID-SLAM"),
    # consistency across layers
    LedgerClaim("no_method_independent_mapping", "4.3", "There is no method-independent mapping between the proxy layers", Q, _SPEAR,
                "rho_method_dependent", "rho differs in sign between the trackers for some family"),
    LedgerClaim("severity_not_difficulty", "4.3", "For SLAM, severity orders the corruption parameters, not necessarily the estimation difficulty",
                Q, _RT, "severity_not_difficulty", "DROID-SLAM rain APE lower at severity 5 than at 1"),
    LedgerClaim("box3", "Result box 3", "Correlations change with the tracker and condition, and nominal corruption severity does not consistently order SLAM difficulty",
                Q, _SPEAR, "box3", "rho method-dependent and rain APE non-monotone"),
    LedgerClaim("fig3a_image_rung", "Fig. 3 caption (a)", r"Learned-tracker margin through the proxy ladder; $\Delta\ape>0$ favors DROID-SLAM",
                C, "proxy ladder margins of the image-space rung (contrast, brightness; run table)", "fig3a_image_rung",
                "image-space rungs favor DPVO (negative), as drawn"),
    # transfer
    LedgerClaim("abstract_transfer", "Abstract", "structured rain and fog proxies preserve the real-world ordering, whereas a simple illumination proxy does not",
                Q, _REAL, "transfer_pattern", "rain and fog same sign, illumination opposite", True),
    LedgerClaim("intro_transfer", "1 Introduction", "Rain and winter preserve the compound-proxy ordering in real data; evening illumination reverses it",
                Q, _REAL, "transfer_pattern", "rain and winter same sign, evening opposite", True),
    LedgerClaim("fig3_caption_transfer", "Fig. 3 caption", "Rain and winter retain the compound-proxy ordering, while real evening illumination reverses to DPVO",
                Q, _REAL, "transfer_pattern", "rain and winter same sign, evening opposite", True),
    LedgerClaim("fig3b_caption", "Fig. 3 caption (b)", "High agreement between two synthetic curves does not guarantee real-world transfer",
                Q, _REAL, "agreement_not_transfer", "DPVO rho = 1.00 for illumination, evening reverses", True),
    LedgerClaim("box4", "Result box 4", "Rain and winter preserve the compound-proxy ordering; evening illumination does not",
                Q, _REAL, "transfer_pattern", "rain and winter same sign, evening opposite", True),
    LedgerClaim("conclusion_transfer", "7 Conclusion", "Rain and winter preserve the compound-proxy ordering in real data; evening illumination does not",
                Q, _REAL, "transfer_pattern", "rain and winter same sign, evening opposite", True),
)
