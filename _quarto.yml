# Quarto website of the report. Build it with `python -m analysis.report_build`, which executes the
# notebooks in notebooks/report_plan.yml with papermill into data/executed/, stages this file, a
# generated index.qmd and the executed notebooks in _build/site/, then renders _site/ with Quarto
# (execution disabled: the pages ARE the executed notebooks) or, without Quarto on PATH, with the
# project's offline nbconvert renderer, which reads the navbar below.
# Navbar hrefs name the notebooks as they appear in the staged folder (notebook file names).
project:
  type: website
  output-dir: _site

execute:
  enabled: false
  freeze: false

website:
  title: "Failure or Drift? — reproduction report"
  navbar:
    left:
      - href: index.qmd
        text: Home
      - text: Inputs
        menu:
          - href: inputs.ipynb
            text: "Inputs: the authors' archive"
      - text: Paper reproduction
        menu:
          - href: paper_run_table.ipynb
            text: Run table
          - href: paper_statistics.ipynb
            text: Statistics
          - href: paper_figures.ipynb
            text: Figures
          - href: paper_numbers.ipynb
            text: Numbers in the text
          - href: paper_audit.ipynb
            text: Audit
          - href: paper_ledger.ipynb
            text: Claims ledger
      - text: Corruptions
        menu:
          - href: corruption_samples.ipynb
            text: Corruption samples
          - href: corruption_parameters.ipynb
            text: "Geometry-aware parameters, depth and fog"
          - href: corrupt_sequence.ipynb
            text: "Generating corrupted sequences: KITTI 07 head"
          - href: corrupt_sequence_tum.ipynb
            text: "Generating corrupted sequences: TUM fr1_xyz head"
      - text: Live study
        menu:
          - href: live_study.ipynb
            text: "Live study: procedural sequence (embedded default)"
          - href: live_coherence.ipynb
            text: "Live study: temporally coherent corruptions (fixed)"
          - href: live_coherence_evolving.ipynb
            text: "Live study: temporally coherent corruptions (evolving)"
          - href: live_study_kitti07.ipynb
            text: "Live study: KITTI 07 head"
          - href: live_study_tum.ipynb
            text: "Live study: TUM fr1_xyz head"
          - href: live_trust.ipynb
            text: "Live study: can a tracker tell when to distrust itself?"
          - href: live_study_long.ipynb
            text: "Live study: long enough to drift (600-frame figure-eight)"
          - href: live_study_tum_whole.ipynb
            text: "Live study: long enough to drift (TUM fr1_xyz whole)"
          - href: sweep.ipynb
            text: Tracker sweep
      - text: Docs
        menu:
          - href: docs/report_contents.md
            text: What the report contains
          - href: docs/verdicts.md
            text: "Failure, drift or no information: the verdict"
          - href: docs/reading_the_report.md
            text: Reading the report
          - href: docs/running.md
            text: "Running pages, inputs and outputs"
          - href: docs/architecture.md
            text: Architecture
          - href: docs/corruptions.md
            text: Corruptions and sequence formats
          - href: docs/trackers.md
            text: Trackers
          - href: docs/live_study.md
            text: The live study
          - href: docs/faults.md
            text: Faults and the verdict each gets
          - href: docs/inputs.md
            text: "Inputs: where they come from, what is verified"
          - href: docs/inputs_and_faults.md
            text: "Input formats, strict checks and run identity"
          - href: docs/trust_signals.md
            text: "Trackers' health signals and what they predict"
          - href: docs/benchmarks.md
            text: Benchmarks

format:
  html:
    toc: true
    code-fold: true
