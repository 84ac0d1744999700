# Modules, in dependency order (dependencies point one way):
# common <- models <- measurements <- config <- sim <- protoconv <- recording <- tools
#   <- engine <- service <- main
foreach(module common models measurements config sim tracking evaluation protoconv recording identity tools engine service main)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()
