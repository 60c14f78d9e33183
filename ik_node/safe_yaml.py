"""
The one YAML reader of ik_node: safe, and refusing aliases.

Parameter files, collision-object files and waypoint files all read through it. None
has a use for aliases (``*name``), and a few nested ones (a "billion laughs" file)
expand to more values than memory holds.
"""

__all__ = ['load']


def load(text):
    """
    Parse YAML text with PyYAML's safe loader, refusing aliases.

    :param text: the document
    :return: the parsed document (dicts, lists, strings, numbers, None)
    :raises yaml.YAMLError: not valid YAML, or an alias (the message gives its line)
    """
    import yaml

    class Loader(yaml.SafeLoader):
        def compose_node(self, parent, index):
            if self.check_event(yaml.AliasEvent):
                mark = self.peek_event().start_mark
                raise yaml.YAMLError(f'a YAML alias at line {mark.line + 1}: aliases are not '
                                     'supported in ik_node files')
            return super().compose_node(parent, index)
    return yaml.load(text, Loader=Loader)
