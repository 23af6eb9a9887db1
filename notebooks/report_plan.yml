# Report plan: the notebooks `python -m analysis.report_build` executes, in this order.
# notebook:   file in this folder; one that does not exist yet is listed as "not present".
# parameters: papermill parameters (literals) for this page.
# requires:   inputs that must be available, else the page is skipped with the reason: the catalogue's inputs
#             (runners/inputs.py: archive, kitti_poses, tum_fr1_xyz_head90, tum_fr1_xyz, kitti_07_head160, corruption_samples;
#             found locally, else fetched and verified), shared (../shared), sequences (any sequences folder).
# grids:      the grids that execute the page (default: both); [full]: only `--grid full` runs it, the default build
#             lists it as not selected, with why, and fetches nothing for it.
# full:       parameter overrides of the heavier grid (`python -m analysis.report_build --grid full`, or
#             `bash scripts/report.sh --grid full`): the default build runs the live pages (and the generation
#             pages, the audit's sensitivity grid) on reduced grids that still draw every figure, sized so a
#             newcomer's first build finishes within 15 minutes on 2 cores (measured: benchmarks/results/report_build.json):
#             one seed per live setting. full repeats every setting (2 seeds), runs all 23 families and the 60-frame
#             scene on the procedural pages, severities 1/3/5 on the shared heads, the evolving-coherence and long pages,
#             20-frame generation pages and the whole sensitivity grid, within 60 minutes (benchmarks/results/report_build_full.json).
# Build-level values (archive, kitti_poses, sequences) are injected into a notebook only when its
# parameters cell declares a parameter of that name and the build was given / found a location.
pages:
  - notebook: inputs.ipynb
    requires: [archive, kitti_poses]
    parameters: {}
  - notebook: paper_run_table.ipynb
    requires: [archive, kitti_poses]
    parameters: {}
  - notebook: paper_statistics.ipynb
    requires: [archive, kitti_poses]
    parameters: {}
  - notebook: paper_figures.ipynb
    requires: [archive, kitti_poses]
    parameters: {}
  - notebook: paper_numbers.ipynb
    requires: [archive, kitti_poses]
    parameters: {}
  # The convention-sensitivity grid re-evaluates the whole archive once per extra convention: the default build shows the
  # page's own convention (time vs frame-index association; about 75 s less cold), --grid full adds a second tolerance (runs
  # it pairs the same way are read back: benchmarks/bench_sensitivity.py) and the SE(3) alignment (every run recomputed).
  - notebook: paper_audit.ipynb
    requires: [archive, kitti_poses]
    parameters: {sensitivity_max_diffs: [0.01], sensitivity_alignments: [sim3]}
    full: {sensitivity_max_diffs: [0.01, 0.05], sensitivity_alignments: [sim3, se3]}
  # Every claim of the paper, checked as published and after the audit's correction (issue 12).
  - notebook: paper_ledger.ipynb
    requires: [archive, kitti_poses]
    parameters: {}
  - notebook: corruption_samples.ipynb
    requires: [kitti_07_head160, tum_fr1_xyz_head90, corruption_samples]
    parameters: {}
  - notebook: corruption_parameters.ipynb
    requires: [kitti_07_head160, tum_fr1_xyz_head90, corruption_samples]
    parameters: {}
  # Corrupted copies of the first 5 (--grid full: 20) frames of each shared sequence (the paper's 23 families, severities 1/3/5).
  - notebook: corrupt_sequence.ipynb
    requires: [kitti_07_head160]
    parameters: {n_frames: 5}
    full: {n_frames: 20}
  - notebook: corrupt_sequence_tum.ipynb
    source: corrupt_sequence.ipynb
    requires: [tum_fr1_xyz_head90]
    parameters: {sequence: tum_fr1_xyz_head90, n_frames: 5}
    full: {n_frames: 20}
  - notebook: sweep.ipynb
    requires: [kitti_07_head160]
    parameters: {}
  # The live pages. The default build runs each setting once (seeds: [0]): every figure is drawn, the seed-bootstrap
  # intervals are absent (a single seed has none, and the pages say so), and a newcomer's first build stays within
  # 15 minutes on 2 cores. --grid full repeats each setting (2 seeds) and runs the heavier grids (all 23 families,
  # the 60-frame scene, ORB-SLAM3 on 8 families). Default procedural pages: the 40-frame scene, 15 families (the
  # coherence pages' 14, so their per-frame runs are the study's, plus brightness+contrast for the third rho pair);
  # ORB-SLAM3 (tracker orbslam3) on clean, gaussian_noise and the fog / fog+contrast pair (tracker_families).
  - notebook: live_study.ipynb
    requires: []
    parameters: {seeds: [0], scene: {width: 192, height: 144, n_frames: 40, seed: 0}, tracker_families: {orbslam3: [gaussian_noise, fog, fog+contrast]},
                 families: [[image_space, gaussian_noise], [image_space, shot_noise], [image_space, impulse_noise], [image_space, motion_blur], [image_space, snow], [image_space, frost], [geometry_aware, iso_noise], [geometry_aware, low_light], [geometry_aware, near_focus], [geometry_aware, far_focus], [geometry_aware, rain], [geometry_aware, fog], [compound, brightness+contrast], [compound, fog+contrast], [compound, rain+contrast]]}
    full: {seeds: [0, 1], scene: {width: 192, height: 144, n_frames: 60, seed: 0}, tracker_families: {orbslam3: [gaussian_noise, motion_blur, fog, low_light, rain, brightness+contrast, fog+contrast, rain+contrast]}, families: paper}
  # The coherence pages' default grid leaves severity 5 to --grid full: at 192x144 sparse_vo fails most severity-5
  # settings, so only 4 of a page's 24 paired settings were at severity 5 (fresh-clone build of 2026-12-20), for
  # a third of its tracker time. The evolving mode's page runs only with --grid full (about 40 s of the default build).
  - notebook: live_coherence.ipynb
    requires: []
    parameters: {seeds: [0], severities: [1, 3], scene: {width: 192, height: 144, n_frames: 40, seed: 0}}
    full: {seeds: [0, 1], severities: [1, 3, 5], scene: {width: 192, height: 144, n_frames: 60, seed: 0}}
  - notebook: live_coherence_evolving.ipynb
    source: live_coherence.ipynb
    requires: []
    grids: [full]
    parameters: {coherent_mode: evolving, seeds: [0, 1], severities: [1, 3, 5], scene: {width: 192, height: 144, n_frames: 60, seed: 0}}
  # The same live-study notebook on the shared real sequences, whole (KITTI 07: 160 frames, about 90 m; TUM fr1_xyz: 90;
  # issue 25), on the long page's grid: clean, the three rho pairs and gaussian_noise at severity 3, one seed,
  # ORB-SLAM3 (the real explicit-failure system) and flow_vo (silent drift) on every family. Severity 3 only: with
  # severities 1/3/5 and 2 seeds the KITTI page alone took about 9.5 min cold on 2 cores (measured on a fresh clone;
  # ORB-SLAM3 about 8 s a run, flow_vo 3 s, and the geometry-aware corruptions of 160 frames at 1226x370), so the
  # rho curves across severities and the seed-bootstrap intervals are left to --grid full (severities 1/3/5, 2 seeds). sparse_vo is not run on the
  # heads: ORB-SLAM3 is the explicit-failure system there, and two trackers per family is what the default build's
  # 15 minutes were measured with (sparse_vo's speed on the heads: benchmarks/results/tracker_versions.json);
  # the procedural pages keep it.
  # The real heads use ORB-SLAM's own FAST thresholds (tracker_config {}), the procedural default lower ones.
  - notebook: live_study_kitti07.ipynb
    source: live_study.ipynb
    requires: [kitti_07_head160]
    parameters: {sequence: kitti_07_head160, n_frames: 0, tracker_config: {}, seeds: [0], trackers: [orbslam3, flow_vo],
                 severities: [3], tracker_families: {}, families: [[image_space, gaussian_noise], [geometry_aware, fog], [compound, fog+contrast], [geometry_aware, rain], [compound, rain+contrast], [geometry_aware, low_light], [compound, brightness+contrast]]}
    full: {severities: [1, 3, 5], seeds: [0, 1]}
  - notebook: live_study_tum.ipynb
    source: live_study.ipynb
    requires: [tum_fr1_xyz_head90]
    parameters: {sequence: tum_fr1_xyz_head90, n_frames: 0, tracker_config: {}, seeds: [0], trackers: [orbslam3, flow_vo],
                 severities: [3], tracker_families: {}, families: [[image_space, gaussian_noise], [geometry_aware, fog], [compound, fog+contrast], [geometry_aware, rain], [compound, rain+contrast], [geometry_aware, low_light], [compound, brightness+contrast]]}
    full: {severities: [1, 3, 5], seeds: [0, 1]}
  # Issue 26: the trackers' health signals tested against their measured local error, on the run records the three
  # live study pages above wrote (nothing is tracked here; a study whose run table is absent is listed as missing).
  - notebook: live_trust.ipynb
    requires: []
    parameters: {studies: [{sequence: synthetic_courtyard, scene: {width: 192, height: 144, n_frames: 40, seed: 0}}, {sequence: kitti_07_head160, n_frames: 0}, {sequence: tum_fr1_xyz_head90, n_frames: 0}]}
    full: {studies: [{sequence: synthetic_courtyard, scene: {width: 192, height: 144, n_frames: 60, seed: 0}}, {sequence: kitti_07_head160, n_frames: 0}, {sequence: tum_fr1_xyz_head90, n_frames: 0}]}
  # Issue 25, "long enough to drift": the same live-study notebook on a 600-frame figure-eight through the courtyard
  # (turns both ways, passes its start twice) at 320x240 with 40 boxes, the resolution and scene on which ORB-SLAM3
  # initialises and tracks the clean route (at 192x144 it loses fog; docs/live_study.md has the measurements); clean,
  # the three rho pairs and gaussian noise at severity 3, 2 seeds, ORB-SLAM3 and flow_vo on every condition. Its page
  # adds drift against distance travelled. Cold it took about 7 min in the full-grid fresh-clone build
  # (benchmarks/results/report_build_full.json), more than the 15-min default build has left: grids [full].
  - notebook: live_study_long.ipynb
    source: live_study.ipynb
    requires: []
    grids: [full]
    parameters: {scene: {width: 320, height: 240, n_frames: 600, seed: 0, route: figure_eight, n_boxes: 40},
                 trackers: [orbslam3, flow_vo], seeds: [0, 1], severities: [3], tracker_families: {},
                 families: [[geometry_aware, fog], [compound, fog+contrast], [geometry_aware, rain], [compound, rain+contrast], [geometry_aware, low_light], [compound, brightness+contrast], [image_space, gaussian_noise]]}
  # The same long-drift grid on TUM fr1_xyz whole (798 frames; the input catalogue's tum_fr1_xyz, fetched from the public
  # TUM .tgz or a user's copy): skipped with the reason where it is not available. ORB-SLAM's own FAST thresholds.
  - notebook: live_study_tum_whole.ipynb
    source: live_study.ipynb
    requires: [tum_fr1_xyz]
    grids: [full]
    parameters: {sequence: tum_fr1_xyz, n_frames: 0, tracker_config: {}, trackers: [orbslam3, flow_vo], seeds: [0, 1],
                 severities: [3], tracker_families: {},
                 families: [[geometry_aware, fog], [compound, fog+contrast], [geometry_aware, rain], [compound, rain+contrast], [geometry_aware, low_light], [compound, brightness+contrast], [image_space, gaussian_noise]]}
