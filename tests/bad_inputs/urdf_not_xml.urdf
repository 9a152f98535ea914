<!-- bad input: the file is not XML
     must: refused saying it does not parse
     expect: parse
-->
robot: this is YAML, not a URDF
