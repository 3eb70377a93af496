site_name: ftnmpc
site_description: Fault-tolerant nonlinear MPC for robot arms (CasADi, NLopt, python-control)
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  figures/**/*.md

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            merge_init_into_class: true

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn

nav:
  - Home: index.md
  - Getting started: getting_started.md
  - Tutorial: tutorial.md
  - Concepts:
      - Plant: concepts/plant.md
      - Predictor: concepts/predictor.md
      - Optimizer: concepts/optimizer.md
      - Controller: concepts/controller.md
      - Wrappers: concepts/wrappers.md
      - Diagnosers: concepts/diagnosers.md
      - Faults: concepts/faults.md
      - Sensors: concepts/sensors.md
      - References: concepts/references.md
      - Campaigns: concepts/campaigns.md
  - How-to guides:
      - Arms from URDF: urdf.md
      - Robots of example-robot-data: robots.md
      - Faults: faults.md
      - Estimation: estimation.md
      - Fault diagnosis: diagnosis.md
      - Offset-free NMPC: offset_free.md
      - Trajectories and limits: trajectories.md
      - Joint lock: joint_lock.md
      - Fault campaigns: campaigns.md
      - Performance: performance.md
      - Results against the paper: results.md
      - The FCC network: fcc.md
      - Design decisions: decisions.md
      - Architecture and extending: architecture.md
      - Testing and mutation testing: testing.md
      - Security: security.md
  - API reference:
      - toolbox.experiment: api/experiment.md
      - toolbox.result: api/result.md
      - toolbox.config: api/config.md
      - toolbox.registry: api/registry.md
      - toolbox.controllers: api/controllers.md
      - toolbox.controllers.optimizers: api/optimizers.md
      - toolbox.predictors: api/predictors.md
      - toolbox.models: api/models.md
      - toolbox.references: api/references.md
      - toolbox.measurement: api/measurement.md
      - toolbox.metrics: api/metrics.md
      - toolbox.ftc: api/ftc.md
      - toolbox.diagnosers: api/diagnosers.md
      - toolbox.campaign: api/campaign.md
