"""Argument types for the command lines: a count or a rate that must be positive is refused by argparse, in one line,
before anything runs (a 0 would record an empty run, divide by zero or draw empty curves); and the one syntax of
keyword arguments every command line of this package reads (``--env-kwargs``, ``--params``)."""

import argparse
import ast
import json
from typing import Any


def positive_int(text: str) -> int:
    """:return: ``text`` as an int >= 1 :raises argparse.ArgumentTypeError: Naming the value otherwise"""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def positive_float(text: str) -> float:
    """:return: ``text`` as a finite float > 0 :raises argparse.ArgumentTypeError: Naming the value otherwise"""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from None
    if not 0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {value:g}")
    return value


def keyword_value(text: str) -> Any:
    """:return: ``text`` as JSON, else as a Python literal (rl-zoo's ``'"unskilled"'``, ``None``), else as a string"""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        pass
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def keyword_arguments(items: list[str] | str | None) -> dict[str, Any]:
    """
    The keyword arguments of ``--env-kwargs`` (and ``--params``) in either of the two forms users bring: rl-zoo's
    ``key:value`` pairs (``hostname:'"172.16.0.2"' copilot_device:null``) or one JSON object
    (``'{"hostname": "172.16.0.2", "copilot_device": null}'``), so that a hint written for one command works for all.

    :param items: The option's words (``nargs="*"``), or one string
    :return: The arguments
    :raises argparse.ArgumentTypeError: For a word that is neither a pair nor a JSON object, naming it
    """
    words = [items] if isinstance(items, str) else list(items or [])
    arguments: dict[str, Any] = {}
    for word in words:
        if word.lstrip().startswith("{"):
            try:
                value = json.loads(word)
            except json.JSONDecodeError as error:
                raise argparse.ArgumentTypeError(f"{word!r} is not a JSON object ({error})") from None
            arguments.update(value)
            continue
        key, colon, value = word.partition(":")
        if not colon or not key.isidentifier():
            raise argparse.ArgumentTypeError(
                f"{word!r} is neither key:value nor a JSON object: write hostname:'\"172.16.0.2\"' or "
                '\'{"hostname": "172.16.0.2"}\''
            )
        arguments[key] = keyword_value(value)
    return arguments
