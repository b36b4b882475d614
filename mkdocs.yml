site_name: kstereo
site_description: Differentiable, composable stereo matching (Kornia-style), RAFT-Stereo, Wavelet-RAFT and a benchmark harness.
docs_dir: docs
strict: true
# The site renders anywhere: opened from disk (file://) or from any static server, with no network.
# Links name page.html rather than a folder (the offline plugin below sets this too); MathJax is
# bundled from a Python package (docs/hooks/bundle_mathjax.py); fonts are the system's.
use_directory_urls: false
# Dead links and anchors are warnings, which --strict (strict: true) turns into errors.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
exclude_docs: |
  hooks/
hooks:
  - docs/hooks/bundle_mathjax.py
nav:
  - Home: index.md
  # Diataxis: tutorials (learning), how-to guides (tasks), explanation (understanding), reference.
  - Tutorials:
      - Getting started: tutorials/getting_started.md
      - Datasets: tutorials/datasets.md
      - Benchmarking: tutorials/benchmarking.md
      - Training: tutorials/training.md
      - Compose your own model: tutorials/compose.md
  - How-to guides:
      - Disparity and depth of a pair: how-to/predict.md
      - Use the official RAFT-Stereo weights: how-to/official_checkpoints.md
      - Measure the frequency convergence: how-to/convergence.md
      - Fine-tune on KITTI: how-to/finetune_kitti.md
      - Register a model: how-to/register_model.md
      - Add a dataset: how-to/add_dataset.md
      - Look inside a model: how-to/inspect_model.md
      - FAQ: how-to/faq.md
  - Explanation:
      - Stereo matching in one page: explanation/stereo_matching.md
      - The idea of the paper: explanation/paper.md
      - Wavelet-RAFT, paper to code: explanation/wavelet_raft.md
      - The iterative frequency adapter: explanation/ifa.md
      - The HP-LSTM: explanation/hp_lstm.md
      - Architecture of the library: architecture.md
      - What kstereo promises (reliability): explanation/reliability.md
      - Results:
          - "Model zoo: cost, weights, exactness": results/model_zoo.md
          - Speed and memory: results/speed.md
          - Training the small models: results/training.md
          - Reproduction of the paper's claims: reproduction.md
          - Measurement log: changelog.md
  - Reference:
      - Conventions: conventions.md
      - Glossary: glossary.md
      - Citation: citation.md
      - Development and the locked toolchain: development.md
      - Models:
          - Registry, RAFT-Stereo, official checkpoints: api/models.md
          - Wavelet-RAFT: api/wavelet_raft.md
          - IGEV-Stereo, Wavelet-IGEV: api/igev_stereo.md
          - Selective-RAFT: api/selective_raft.md
          - Checkpoints: api/checkpoint.md
          - Precision (inference and training): api/precision.md
          - Command line: api/cli.md
          - ONNX export: api/export.md
      - Components:
          - Samples and outputs: api/types.md
          - Wavelets: api/wavelets.md
          - Encoders: api/encoders.md
          - High-frequency extractor: api/high_frequency.md
          - Correlation: api/correlation.md
          - Frequency attention (IFA): api/attention.md
          - Update operators: api/update.md
          - HP-LSTM: api/hp_lstm.md
          - Upsampling and padding: api/upsample.md
          - Augmentation: api/augmentation.md
          - Losses: api/losses.md
          - Metrics: api/metrics.md
          - Depth and point clouds: api/geometry.md
          - Training: api/training.md
          - Self-supervised adaptation: api/adaptation.md
      - Data loaders:
          - Overview: api/data_loaders.md
          - File formats: api/data_loaders_formats.md
          - Synthetic scenes: api/data_loaders_synthetic.md
          - Scene Flow: api/data_loaders_sceneflow.md
          - KITTI: api/data_loaders_kitti.md
          - ETH3D: api/data_loaders_eth3d.md
          - Middlebury: api/data_loaders_middlebury.md
          - Motorcycle: api/data_loaders_motorcycle.md
          - Aloe: api/data_loaders_aloe.md
          - Fake layouts: api/data_loaders_fake_layouts.md
      - Benchmark:
          - Overview: api/benchmark.md
          - Protocols: api/benchmark_protocols.md
          - Baselines: api/benchmark_baselines.md
          - Methods: api/benchmark_methods.md
          - Prediction folders: api/benchmark_predictions.md
          - Reports: api/benchmark_report.md
          - Error maps: api/benchmark_visualize.md
          - Convergence: api/benchmark_convergence.md
          - Speed and memory suites: api/speed.md
theme:
  name: material
  font: false  # no request to Google Fonts: the system fonts, online and offline alike
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.snippets:
      check_paths: true
extra_javascript:
  - js/mathjax-config.js
  - assets/mathjax/tex-mml-chtml.js  # copied into the site by docs/hooks/bundle_mathjax.py
extra:
  # Search from file://: the offline plugin adds a Worker shim from a CDN unless a polyfill named
  # iframe-worker is listed; this one is the project's own (docs/js/iframe-worker.js).
  polyfills:
    - js/iframe-worker.js
plugins:
  - search
  - offline
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            # the dataset classes' directory trees (LAYOUT) in their docstrings
            extensions: [docs/hooks/griffe_layouts.py]
            docstring_style: google
            show_source: false
            show_root_heading: true
            members_order: source
            heading_level: 2
