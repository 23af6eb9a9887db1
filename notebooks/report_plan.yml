# Report plan: the notebooks `python -m analysis.report_build` executes, in this order.
# notebook:   file in this folder; one that does not exist yet is listed as "not present".
# parameters: papermill parameters (literals) for this page.
# requires:   inputs that must be available, else the page is skipped with the reason:
#             archive (the authors' archive), shared (../shared), kitti_poses, sequences.
# full:       parameter overrides of the heavier grid (`python -m analysis.report_build --grid full`, or
#             `bash scripts/report.sh --grid full`): the default build runs the live pages on reduced grids
#             (2 seeds; a 12-family subset on the real heads) that still draw every figure, sized so a newcomer's
#             first build finishes in minutes; full restores each notebook's own defaults (3 seeds, all 23 families).
# Build-level values (archive, kitti_poses, sequences) are injected into a notebook only when its
# parameters cell declares a parameter of that name and the build was given / found a location.
pages:
  - notebook: inputs.ipynb
    requires: [archive]
    parameters: {}
  - notebook: paper_run_table.ipynb
    requires: [archive]
    parameters: {}
  - notebook: paper_statistics.ipynb
    requires: [archive]
    parameters: {}
  - notebook: paper_figures.ipynb
    requires: [archive]
    parameters: {}
  - notebook: paper_numbers.ipynb
    requires: [archive]
    parameters: {}
  # The convention-sensitivity grid re-evaluates the whole archive once per extra convention (about 3 min each
  # cold on 2 cores): the default build varies the association tolerance only, --grid full the alignment too.
  - notebook: paper_audit.ipynb
    requires: [archive]
    parameters: {sensitivity_max_diffs: [0.01, 0.05], sensitivity_alignments: [sim3]}
    full: {sensitivity_alignments: [sim3, se3]}
  # Every claim of the paper, checked as published and after the audit's correction (issue 12).
  - notebook: paper_ledger.ipynb
    requires: [archive]
    parameters: {}
  - notebook: corruption_samples.ipynb
    requires: [sequences]
    parameters: {}
  - notebook: corruption_parameters.ipynb
    requires: [sequences, shared]
    parameters: {}
  # Corrupted copies of the first 20 frames of each shared sequence (the paper's 23 families, severities 1/3/5).
  - notebook: corrupt_sequence.ipynb
    requires: [sequences]
    parameters: {}
  - notebook: corrupt_sequence_tum.ipynb
    source: corrupt_sequence.ipynb
    requires: [sequences]
    parameters: {sequence: tum_fr1_xyz_head90}
  - notebook: sweep.ipynb
    requires: [sequences]
    parameters: {}
  - notebook: live_study.ipynb
    requires: []
    parameters: {seeds: [0, 1]}
    full: {seeds: [0, 1, 2]}
  - notebook: live_coherence.ipynb
    requires: []
    parameters: {seeds: [0, 1]}
    full: {seeds: [0, 1, 2]}
  - notebook: live_coherence_evolving.ipynb
    source: live_coherence.ipynb
    requires: []
    parameters: {coherent_mode: evolving, seeds: [0, 1]}
    full: {seeds: [0, 1, 2]}
  # The same live-study notebook on the shared real sequences, reduced for the report build
  # (40-frame heads, severities 1/3/5, 2 seeds, 12 of the 23 families: every branch, the three rho pairs);
  # --grid full: all 23 families and 3 seeds. The whole study: n_frames 0 and severities [1, 2, 3, 4, 5].
  # ORB-SLAM3 (tracker orbslam3) runs on every live page on its reduced grid (notebook parameter tracker_families);
  # the real heads use ORB-SLAM's own FAST thresholds (tracker_config {}), the procedural default lower ones.
  - notebook: live_study_kitti07.ipynb
    source: live_study.ipynb
    requires: [sequences]
    parameters: {sequence: kitti_07_head160, n_frames: 40, tracker_config: {}, seeds: [0, 1],
                 families: [[image_space, gaussian_noise], [image_space, motion_blur], [image_space, jpeg_compression], [image_space, brightness], [image_space, contrast], [geometry_aware, fog], [geometry_aware, rain], [geometry_aware, low_light], [geometry_aware, near_focus], [compound, brightness+contrast], [compound, fog+contrast], [compound, rain+contrast]]}
    full: {families: paper, seeds: [0, 1, 2]}
  - notebook: live_study_tum.ipynb
    source: live_study.ipynb
    requires: [sequences]
    parameters: {sequence: tum_fr1_xyz_head90, n_frames: 40, tracker_config: {}, seeds: [0, 1],
                 families: [[image_space, gaussian_noise], [image_space, motion_blur], [image_space, jpeg_compression], [image_space, brightness], [image_space, contrast], [geometry_aware, fog], [geometry_aware, rain], [geometry_aware, low_light], [geometry_aware, near_focus], [compound, brightness+contrast], [compound, fog+contrast], [compound, rain+contrast]]}
    full: {families: paper, seeds: [0, 1, 2]}
