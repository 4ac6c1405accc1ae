"""Injected faults (`[[faults]]`, docs/faults.md): the kinds (`kinds`), how each is put into the
simulation (`inject`), and the mission's monitors that notice them from the signals an autopilot has
(`detect`). The mission never reads the injected faults; only the summary's report matches them with
what the monitors found (`report`)."""
