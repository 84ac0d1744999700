# Modules, in dependency order (dependencies point one way):
# common <- models <- measurements <- config <- drivers <- identity <- sim <- tracking
#   <- evaluation <- protoconv <- recording <- perception <- tools <- engine
#   <- service <- main
foreach(module common models measurements config drivers identity sim tracking evaluation uwb_analysis protoconv recording perception camera_input tools engine service main)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()
