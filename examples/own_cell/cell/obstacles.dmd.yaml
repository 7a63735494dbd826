# The cell's obstacles, included by ../scenario.yaml. A relative `file:` resolves against this
# file's folder; package://my_cell/... against the package the scenario lists under `packages:`.
directives:
- add_model:
    name: post
    file: post.sdf
- add_weld:
    parent: world
    child: post::base
    X_PC:
      translation: [-0.95, 0.85, 0.0]
- add_model:
    name: cable_tray
    file: package://my_cell/cable_tray.sdf
- add_weld:
    parent: world
    child: cable_tray::base
    X_PC:
      translation: [-0.6, 0.0, 2.4]
