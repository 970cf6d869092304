"""The safety supervisor: rules over plain data, checked every tick."""
