# The documentation site: `mkdocs build --strict` (tests/test_docs.py builds it in CI; a broken link
# or reference fails). MkDocs with Material: Markdown pages like the README they came from, the
# CLI reference generated from the click commands (mkdocs-click) and the Python API from the
# docstrings (mkdocstrings), with no hand-written option lists.
site_name: modelgen
site_description: Robot mass and inertia tables and transmission laws in; verified, firmware-ready C out.
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
  palette:
    - scheme: default
markdown_extensions:
  - tables
  - admonition
  - attr_list
  - toc:
      permalink: true
  - mkdocs-click
  - pymdownx.highlight
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            heading_level: 2
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Your own arm from scratch: tutorials/belt-arm.md
      - Robot descriptions: tutorials/own-robot.md
      - An arm from a URDF: tutorials/urdf.md
      - Adding a controller law: tutorials/controller-law.md
      - A study on a Dask cluster: tutorials/dask-cluster.md
      - The firmware example under QEMU: tutorials/firmware-qemu.md
  - Explanations:
      - Modelling notes (the SPRINTA's data and decisions): explanations/modelling-notes.md
      - Derivation and its checks: explanations/derivation.md
      - Generated C: explanations/generated-c.md
      - Timing budgets: explanations/budgets.md
      - Firmware targets: explanations/targets.md
      - Model-accuracy report: explanations/accuracy-report.md
      - Controllers and simulation: explanations/controllers.md
      - Parameter identification: explanations/identification.md
      - Bad input, output folders, faults: faults.md
      - Layout of the code: explanations/layout.md
  - The SPRINTA case study:
      - Reference plant and calibration: case-study/calibration.md
      - Deviations from the printed thesis: case-study/deviations.md
  - Benchmarks: benchmarks.md
  - Reference:
      - Command line: reference/cli.md
      - Python API: reference/api.md
      - C API of the SPRINTA package: reference/c-api-sprinta.md
      - C API of the planar2 package: reference/c-api-planar2.md
      - Input formats:
          - Description (ROBOT.toml): formats/description.md
          - Controllers (ROBOT.controllers.toml): formats/controllers.md
          - Study (ROBOT.study.toml): formats/study.md
          - Plant (ROBOT.plant.toml): formats/plant.md
          - Budgets (ROBOT.budgets.toml): formats/budgets.md
          - Firmware target (targets/NAME.toml): formats/target.md
          - Description overlay (ROBOT.identified.toml): formats/overlay.md
