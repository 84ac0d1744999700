# The web dashboard (clients/dashboard): a Node server and a static page, with
# no build step. Its tests run with `node --test`:
#   dashboard_unit     the 95 % ellipse maths, the top view's projection, the
#                      command line (no tetherd, no browser)
#   dashboard_browser  two real tetherd, the dashboard server and Debian's
#                      Chromium (headless, driven by playwright-core); it skips
#                      itself, saying why, when /usr/bin/chromium is missing
# Both need node and node_modules (clients/dashboard/setup runs npm ci;
# scripts/setup calls it). node_modules is looked for at configure time.
find_program(TETHER_NODE node)
if(NOT TETHER_NODE)
  message(WARNING "clients/dashboard: node not found (Debian: nodejs): no dashboard tests")
  return()
endif()
if(NOT EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/node_modules)
  message(WARNING "clients/dashboard: node_modules missing: run clients/dashboard/setup "
                  "(or scripts/setup), then configure again; no dashboard tests")
  return()
endif()
if(NOT TARGET tetherd)
  message(WARNING "clients/dashboard: no tetherd target: no dashboard browser test")
endif()

add_test(NAME dashboard_unit
  COMMAND ${TETHER_NODE} --test --test-reporter=spec ${CMAKE_CURRENT_SOURCE_DIR}/test/unit.test.js
  WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
set_tests_properties(dashboard_unit PROPERTIES LABELS clients TIMEOUT 60)

if(TARGET tetherd)
  add_test(NAME dashboard_browser
    COMMAND ${TETHER_NODE} --test --test-reporter=spec ${CMAKE_CURRENT_SOURCE_DIR}/test/browser.test.js
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(dashboard_browser PROPERTIES
    ENVIRONMENT "TETHERD=$<TARGET_FILE:tetherd>;TETHER_SOURCE_DIR=${PROJECT_SOURCE_DIR};TETHER_DEFAULT_ASSETS_DIR=${TETHER_DEFAULT_ASSETS_DIR};TETHER_ARTIFACTS_DIR=${CMAKE_BINARY_DIR}/artifacts"
    # Two tetherd and a browser on two cores; the simulator runs in real time.
    RUN_SERIAL TRUE
    TIMEOUT 180
    SKIP_REGULAR_EXPRESSION "dashboard_browser: SKIP: "
    LABELS clients)
endif()
