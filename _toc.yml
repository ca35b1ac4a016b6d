# Table of contents: https://jupyterbook.org/en/stable/structure/toc.html
format: jb-book
root: book/intro
parts:
  - caption: Getting started
    chapters:
      - file: book/notation
  - caption: Landmark mapping
    numbered: true
    chapters:
      - file: book/01_landmark_maps
      - file: book/02_range_bearing_sensor
      - file: book/03_bayesian_mapping
      - file: book/04_symbolic_jacobians
      - file: book/05_ekf_update
      - file: book/06_chi_square_gate
      - file: book/07_initialization
      - file: book/08_data_association
      - file: book/09_features_from_scans
      - file: book/10_the_mapper
      - file: book/11_scaling
      - file: book/12_map_management
      - file: book/13_when_the_model_is_wrong
      - file: book/14_problems
      - file: book/15_summary
  - caption: Exercises
    # The students' notebooks (unexecuted: _config.yml's execute.exclude_patterns), with the
    # chapters' launch buttons. Listed one by one, not globbed: the page order is the
    # exercises' order and a new notebook is added here on purpose.
    chapters:
      - file: exercises/ex01_measurement_model
      - file: exercises/ex02_jacobians
      - file: exercises/ex03_ekf_update
      - file: exercises/ex04_gating
      - file: exercises/ex05_initialization
      - file: exercises/ex06_association
      - file: exercises/ex07_mapper
      - file: exercises/ex08_map_management
      - file: exercises/ex09_features
      - file: exercises/ex10_calibration
  - caption: Appendices
    chapters:
      - file: book/appendix_labs
      - file: book/lecturers_guide
      - file: book/bibliography
