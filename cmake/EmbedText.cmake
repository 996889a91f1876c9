# cmake -DIN=file -DOUT=header -P EmbedText.cmake: the file as a C++ raw string kTable1Json.
file(READ ${IN} content)
file(WRITE ${OUT} "// Generated from ${IN}; do not edit.\n#pragma once\ninline constexpr const char* kTable1Json = R\"dilute_json(${content})dilute_json\";\n")
