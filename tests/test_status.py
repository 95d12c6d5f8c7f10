"""flexbeam.Status is flexbeam_status: the same names and values as the C header, a message each."""

from __future__ import annotations

import re
from pathlib import Path

from flexbeam import Status, runtime

HEADER = Path(__file__).resolve().parents[1] / "runtime" / "include" / "flexbeam.h"


def test_status_equals_the_c_enum():
    text = HEADER.read_text()
    body = re.search(r"typedef enum \{(.*?)\} flexbeam_status;", text, flags=re.S).group(1)
    c = {name: int(value) for name, value in re.findall(r"FLEXBEAM_(\w+)\s*=\s*(\d+)", body)}
    assert c == {name: int(m) for name, m in Status.__members__.items()}


def test_every_flag_has_its_own_message_and_combinations_describe_each():
    messages = {m: runtime.status_message(m) for m in Status.__members__.values()}
    assert len(set(messages.values())) == len(messages)
    both = Status.OUTSIDE_OMEGA | Status.SATURATED
    assert both.describe() == f"{messages[Status.OUTSIDE_OMEGA]}; {messages[Status.SATURATED]}"
    assert Status(20) == both and int(both) == 20
