site_name: torchrl-gamma
site_description: γ-models and γ-model value expansion for TorchRL
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  _ext/
  # each results folder's README.md (command, commit, configuration) is for the repository:
  # on the site it would take the place of the results page of the same name
  results/**/README.md

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

nav:
  - Home: index.md
  - Guide: guide.md
  - Recipes: recipes.md
  - Results:
      - Control: results/control.md
      - Prediction: results/prediction.md
      - Learning curves at γ = 0.99: results/learning_curves.md
      - Speed: results/speed.md
      - Reward transfer: results/reward_transfer.md
      - Acting on any reward (GPI): results/gpi.md
  - Ablations: ablations.md
  - API:
      - functional: api/functional.md
      - modules: api/modules.md
      - objectives: api/objectives.md
      - value: api/value.md
      - envs: api/envs.md
      - validation: api/validation.md

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            docstring_options:
              # "x, y: ..." documents two arguments in one line; types live in the signatures
              warn_unknown_params: false
              warn_missing_types: false
            extensions:
              - docs/_ext/rst_docstrings.py:RstDocstrings

validation:
  # Links from the pages to files outside docs/ (scripts, CSVs in the repository) are not part
  # of the site; tests/test_docs.py checks that every relative link and anchor resolves.
  links:
    not_found: info
    anchors: warn
    absolute_links: info
    unrecognized_links: info
