"""The plant side of jetcub: ``plant.dart_plant`` (the robot in DART, with the plant-side
imperfections of :class:`plant.dart_plant.PlantConfig`; its parts ``plant.thrust``,
``plant.joints``, ``plant.skeleton`` and ``plant.trim``) and ``plant.sensors`` (the interface
between plant and controller: measurement delay and noise, sensor freeze, command delay; numpy
only). Nothing is imported here, so ``plant.sensors`` loads without dartpy."""
