"""Which graph topics the recorder takes (pure: no rclpy), shared by the recorder and the
bring-up, which waits until the recorder has subscribed to them."""

from __future__ import annotations

_HIDDEN_SUFFIXES = ("/_service_event",)
_HIDDEN_PARTS = ("/_action/",)


def is_recordable(topic: str) -> bool:
    """False for service-event and hidden action topics, which are never recorded."""
    return not (topic.endswith(_HIDDEN_SUFFIXES) or any(p in topic for p in _HIDDEN_PARTS))


def in_namespace(topic: str, namespace: str) -> bool:
    """``topic`` is ``namespace`` or below it (``/`` holds everything)."""
    ns = namespace.rstrip("/")
    return ns == "" or topic == ns or topic.startswith(ns + "/")


def select_topics(names_and_types: list[tuple[str, list[str]]], explicit: tuple[str, ...],
                  namespace: str, include_clock: bool) -> list[tuple[str, list[str]]]:
    """The graph's topics this recorder wants (types still a list: callers reject >1)."""
    chosen = []
    for name, types in names_and_types:
        if not is_recordable(name):
            continue
        if explicit:
            wanted = name in explicit
        else:
            wanted = in_namespace(name, namespace) or (include_clock and name == "/clock")
        if wanted:
            chosen.append((name, list(types)))
    return chosen
