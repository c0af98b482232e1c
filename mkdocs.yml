site_name: clothfling
site_description: Dynamic bimanual cloth flinging with DMPs and PPO, from a laptop CPU to one GPU.
docs_dir: docs
strict: true
nav:
  - Home: index.md
  - Reproduction: reproduction.md
  - Commands: commands.md
  - Python API (FlingEnv, Gymnasium, SB3): python-api.md
  - Physics: physics.md
  - Simulator layout: sim.md
  - Limits and what is not reproduced: limits.md
  - Training recipe: recipe.md
  - Benchmarks: benchmarks.md
  - Distributed training: distributed.md
  - Materials: materials.md
  - Real robots: robot.md
  - Reliability: reliability.md
  - Conventions: conventions.md
  - Layout: layout.md
  - API reference: reference.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: null
            show_source: false
            members_order: source
            show_root_heading: true
            heading_level: 2
markdown_extensions:
  - tables
  - toc:
      permalink: true
validation:
  links:
    not_found: warn
    absolute_links: info
    unrecognized_links: info
