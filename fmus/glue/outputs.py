"""The output groups: each computed once per change of the state or the inputs, never raising.

An FMU gives its outputs in groups that can be computed apart (:meth:`OutputCache.output_groups`).
A read computes only the groups of what it reads, so a host that reads the plant's angles
computes no energy; a read of every group after a change calls ``compute_outputs`` once, which
shares their work. The values stay in ``_outputs`` until a step, a restored state or an input
sets it to None. A group that cannot be computed is NaN (logged as an error), and an output that
becomes non-finite is logged as a warning: no exception leaves an FMI call (:mod:`fmus.glue.calls`).
"""
import math

from .. import fmi_backend as fmi

Status = fmi.Status


class OutputCache:
    """Mixin of :class:`fmus.glue.slave.GlueSlave`: the outputs of the current state and inputs, by groups.

    Its attributes, set up by ``GlueSlave.__init__``: ``_outputs``, ``_uncomputed`` and ``_nonfinite``;
    ``_layout`` is made by the first read (:meth:`_output_layout`).
    """

    def output(self, k):
        """The k-th output; its group of :meth:`output_groups` is computed once per change of state or inputs.

        Parameters
        ----------
        k : int
            The output's position in the order of declaration.

        Returns
        -------
        float
            Never raises: all outputs of a group are NaN (logged as an error) if they cannot be computed,
            and an output that becomes non-finite (an overflow to inf, a NaN) is logged as a warning.
        """
        group = self._output_layout()[1][k]
        values = self._outputs
        if values is None or group in self._uncomputed:
            values = self._computed((group,))
        return values[k]

    def compute_outputs(self):
        """Every output, in the order of declaration (subclasses)."""
        raise NotImplementedError

    def output_groups(self):
        """The outputs in the order of declaration, in groups that can be computed apart: ``((count, compute), ...)``.

        ``compute()`` gives the group's ``count`` values, the same as :meth:`compute_outputs` gives for
        them. A read computes only the groups of what it reads, each by its own ``compute``; a read of
        every group after a change, by :meth:`compute_outputs` (all at once, which shares their work).
        So a host that reads the plant's angles computes no energy. Default: one group.
        """
        return ((len(self._output_names), self.compute_outputs),)

    def _output_layout(self):
        """``(groups, group of each output position, slice of each group)`` of :meth:`output_groups`, made once."""
        layout = self.__dict__.get("_layout")
        if layout is None:
            groups = self.output_groups()
            of = tuple(g for g, (count, _) in enumerate(groups) for _ in range(count))
            if len(of) != len(self._output_names):
                raise ValueError(f"{type(self).__name__}: output_groups give {len(of)} values for "
                                 f"{len(self._output_names)} outputs")
            ends = [0]
            for count, _ in groups:
                ends.append(ends[-1] + count)
            layout = self._layout = (groups, of, tuple(map(slice, ends[:-1], ends[1:])))
        return layout

    def _computed(self, groups):
        """The outputs (:attr:`_outputs`, all of them in order), with those of ``groups`` computed.

        Until every group is, the values of the :attr:`_uncomputed` ones are NaN placeholders, never read.
        ``_uncomputed`` is always set before the placeholders are stored, so that an interrupt between
        the two leaves nothing a later read takes for a value.
        """
        parts, _, slices = self._output_layout()
        values, names = self._outputs, self._output_names
        if values is None:
            self._uncomputed = set(range(len(parts)))
            every = self._all_at_once() if len(groups) == len(parts) else None
            values = self._outputs = [math.nan] * len(names) if every is None else every
            if every is not None:
                self._uncomputed.clear()
        for group in self._uncomputed.intersection(groups):
            values[slices[group]] = self._floats(parts[group][1], names[slices[group]])
            self._uncomputed.discard(group)
        return values

    def _all_at_once(self):
        """:meth:`compute_outputs` as a list of floats, or None if it fails (each group is then computed apart,
        so that only the group that fails is NaN, as when the groups are read one by one)."""
        try:
            values = list(map(float, self.compute_outputs()))
        except Exception:  # noqa: BLE001 - the groups, computed apart, name what fails
            return None
        if len(values) != len(self._output_names):
            return None
        if self._nonfinite or not math.isfinite(sum(values)):  # a sum is finite only if every term is
            self._note_nonfinite(self._output_names, values)
        return values

    def _floats(self, compute, names):
        """``compute()`` as floats, one per name; NaN for each (logged as an error) if it cannot be computed."""
        try:
            values = tuple(map(float, compute()))
            if len(values) != len(names):
                raise ValueError(f"{len(values)} values for {len(names)} outputs")
        except Exception as error:  # a getter returns NaN for what it cannot compute (see the module docstring)
            values = (math.nan,) * len(names)
            self.log(f"outputs {', '.join(names)} at t = {self.now!r} cannot be computed ({error!r}): they are NaN",
                     Status.error)
        if self._nonfinite or not math.isfinite(sum(values)):  # a sum is finite only if every term is
            self._note_nonfinite(names, values)
        return values

    def _note_nonfinite(self, names, values):
        bad = {name: v for name, v in zip(names, values) if not math.isfinite(v)}
        for name in bad.keys() - self._nonfinite:
            self.log(f"output {name} = {bad[name]!r} at t = {self.now!r} is not finite", Status.warning)
        self._nonfinite = (self._nonfinite - set(names)) | set(bad)
