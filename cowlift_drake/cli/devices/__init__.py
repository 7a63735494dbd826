"""The device sub-commands: :mod:`.fanuc` (``fake-fanuc``, ``fanuc-bridge``), :mod:`.ft300`
(``ft300-bridge``, ``fake-ft300``) and :mod:`.gripper` (``gripper-bridge``, ``gripper-sim``)."""
