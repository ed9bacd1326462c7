"""Pieces shared by the tests that drive scripted value functions as learners."""


class LearnsNothing:
    """A mixin giving a scripted ``q_values`` class the learner calls, which do nothing."""

    def begin_episode(self):
        pass

    def update(self, *args, **kwargs):
        pass

    def end_episode(self):
        pass
