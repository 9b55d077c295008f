"""Populations, views and assemblies, as PyNN's mock backend keeps them: parameters as arrays."""

from __future__ import annotations

import numpy as np
from pyNN import common, errors
from pyNN.parameters import ParameterSpace, simplify
from pyNN.standardmodels import StandardCellType

from . import simulator
from .recording import Recorder


class Assembly(common.Assembly):
    _simulator = simulator


class PopulationView(common.PopulationView):
    _assembly_class = Assembly
    _simulator = simulator

    def _get_parameters(self, *names):
        native = self.celltype.get_native_names(*names) if isinstance(self.celltype, StandardCellType) else names
        space = ParameterSpace({n: simplify(np.asarray(self.parent._parameters[n])[self.mask]) for n in native}, shape=(self.size,))
        return self.celltype.reverse_translate(space) if isinstance(self.celltype, StandardCellType) else space

    def _set_parameters(self, parameter_space):
        for name, value in parameter_space.items():
            try:
                self.parent._parameters[name][self.mask] = value.evaluate(simplify=True)
            except ValueError as error:
                raise errors.InvalidParameterValueError(f"{name} should not be of type {type(value)}") from error

    def _set_initial_value_array(self, variable, initial_values):
        if variable == "v":
            values = np.array(np.broadcast_to(self.parent._initial_v, (self.parent.size,)), dtype=float)
            values[self.mask] = initial_values.evaluate(simplify=False) if hasattr(initial_values, "evaluate") else initial_values
            self.parent._initial_v = values

    def _get_view(self, selector, label=None):
        return PopulationView(self, selector, label)


class Population(common.Population):
    __doc__ = common.Population.__doc__
    _simulator = simulator
    _recorder_class = Recorder
    _assembly_class = Assembly

    def _create_cells(self):
        ids = np.arange(simulator.state.id_counter, simulator.state.id_counter + self.size)
        self.all_cells = np.array([simulator.ID(i) for i in ids], dtype=simulator.ID)
        self._mask_local = np.ones(self.size, dtype=bool)
        space = self.celltype.native_parameters if isinstance(self.celltype, StandardCellType) else self.celltype.parameter_space
        space.shape = (self.size,)
        space.evaluate(simplify=False)
        self._parameters = space.as_dict()
        self._initial_v = 0.0
        for i in self.all_cells:
            i.parent = self
        simulator.state.id_counter += self.size
        simulator.state.populations.append(self)

    def _set_initial_value_array(self, variable, initial_values):
        if variable == "v":
            self._initial_v = initial_values.evaluate(simplify=False) if hasattr(initial_values, "evaluate") else initial_values

    def _get_view(self, selector, label=None):
        return PopulationView(self, selector, label)

    def _get_parameters(self, *names):
        native = self.celltype.get_native_names(*names) if isinstance(self.celltype, StandardCellType) else names
        space = ParameterSpace({n: simplify(self._parameters[n]) for n in native}, shape=(self.local_size,))
        return self.celltype.reverse_translate(space) if isinstance(self.celltype, StandardCellType) else space

    def _set_parameters(self, parameter_space):
        parameter_space.evaluate(simplify=False, mask=self._mask_local)
        for name, value in parameter_space.items():
            self._parameters[name] = value
