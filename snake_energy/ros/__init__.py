"""The energy monitor node: messages in, :class:`snake_energy.monitor.EnergyBook` calls, figures out."""
