site_name: dockhomotopy
site_description: Optimal docking trajectories for a space robot, by probability-one homotopy in JAX.
site_author: the dockhomotopy developers
copyright: Copyright &copy; 2026 the dockhomotopy developers (MIT licence)

strict: true  # a warning fails the build (CI runs `mkdocs build --strict` as well)

theme:
  name: material
  font: false  # system fonts: the site reads the same offline
  features:
    - navigation.sections
    - navigation.expand
    - toc.integrate
    - content.code.copy
  palette:
    - scheme: default
      primary: white
      accent: indigo
      toggle:
        icon: material/weather-night
        name: Switch to dark mode
    - scheme: slate
      primary: black
      accent: indigo
      toggle:
        icon: material/weather-sunny
        name: Switch to light mode

# The notebooks are docs/notebooks, a link to notebooks/ at the root; checkpoints stay out.
exclude_docs: |
  _hooks.py
  .ipynb_checkpoints/

# docs/_hooks.py writes each API page's list of objects from dockhomotopy/__init__.py.
hooks:
  - docs/_hooks.py

markdown_extensions:
  - admonition
  - attr_list
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.superfences
  - toc:
      permalink: "¤"
      toc_depth: 3

plugins:
  - search
  - mkdocs-jupyter:
      execute: false  # rendered as stored; tests/test_notebooks.py runs them
      include_source: true
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          options:
            # Docstrings are Markdown in diffrax's style (**Arguments:** lists) and render
            # as written: no docstring style is parsed, so none can be "wrong".
            docstring_style: null
            # Import the package: equinox Modules' fields and signatures exist at run time.
            force_inspection: true
            heading_level: 2
            show_root_heading: true
            show_root_full_path: true
            show_root_toc_entry: true
            show_bases: false
            show_source: false
            show_if_no_docstring: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            inherited_members: false
            filters: ["!^_", "^__init__$", "^__call__$"]
            merge_init_into_class: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true

nav:
  - Home: index.md
  - The formulation: formulation.md
  - Outputs and their schema: outputs.md
  - Notebooks:
      - Quick start: notebooks/01_quickstart.ipynb
      - The probability-one experiment: notebooks/02_probability_one.ipynb
      - A sweep over beta: notebooks/03_beta_sweep.ipynb
      - Soft docking (Examples 2 and 3): notebooks/04_soft_docking.ipynb
      - Orbital and tumbling targets, a free-floating base: notebooks/05_orbital_targets.ipynb
      - Soft docking with accelerations: notebooks/06_soft_docking_accelerations.ipynb
  - Distributed sweeps: distributed.md
  - API:
      - The homotopy tracker: api/tracker.md
      - The formulation: api/formulation.md
      - The paper's examples: api/examples.md
      - Solving, sweeps and analysis: api/solving.md
      - Figures (dockhomotopy.plot): api/plot.md
