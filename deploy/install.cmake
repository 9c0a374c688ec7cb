# Run by `cmake --install` (install(SCRIPT) in deploy/CMakeLists.txt): the configuration files, the
# systemd unit and the sysusers entry, with the paths of the prefix installed to. For --prefix /usr
# they stay as shipped (/usr/bin, /etc/qtraj, /var/lib/qtraj); for any other prefix P they become
# P/bin, P/etc/qtraj and P/var/lib/qtraj, so that a staged install is consistent with itself:
# the installed qtraj-server.conf names the installed Cyclone configuration and task directory.
# A configuration file an operator has changed is kept; the shipped one is put beside it as
# FILE.dist.
#
# QTRAJ_DEPLOY_SOURCE: the source tree's deploy/ folder (set by deploy/CMakeLists.txt).
set(_prefix "${CMAKE_INSTALL_PREFIX}")
string(REGEX REPLACE "/+$" "" _prefix "${_prefix}")
if(_prefix STREQUAL "/usr" OR _prefix STREQUAL "")
  set(_bindir "/usr/bin")
  set(_sysconf "/etc")
  set(_state "/var/lib")
  set(_unitdir "/usr/lib/systemd/system")
  set(_sysusers "/usr/lib/sysusers.d")
  set(_docdir "/usr/share/doc/qtraj")
else()
  set(_bindir "${_prefix}/bin")
  set(_sysconf "${_prefix}/etc")
  set(_state "${_prefix}/var/lib")
  set(_unitdir "${_prefix}/lib/systemd/system")
  set(_sysusers "${_prefix}/lib/sysusers.d")
  set(_docdir "${_prefix}/share/doc/qtraj")
endif()

function(_qtraj_rewrite text out)
  string(REPLACE "/usr/bin/" "${_bindir}/" text "${text}")
  string(REPLACE "/etc/qtraj" "${_sysconf}/qtraj" text "${text}")
  string(REPLACE "/var/lib/qtraj" "${_state}/qtraj" text "${text}")
  string(REPLACE "/usr/share/doc/qtraj" "${_docdir}" text "${text}")
  set(${out} "${text}" PARENT_SCOPE)
endfunction()

# Writes SRC (paths rewritten when REWRITE) to DIR/NAME under DESTDIR.
function(_qtraj_put src dir name rewrite keep_changed)
  file(READ "${src}" text)
  if(rewrite)
    _qtraj_rewrite("${text}" text)
  endif()
  set(dest "$ENV{DESTDIR}${dir}/${name}")
  if(keep_changed AND EXISTS "${dest}")
    file(READ "${dest}" old)
    if(NOT old STREQUAL text)
      message(STATUS "Kept: ${dest} (changed locally; the shipped one is ${dest}.dist)")
      set(dest "${dest}.dist")
    endif()
  endif()
  message(STATUS "Installing: ${dest}")
  get_filename_component(d "${dest}" DIRECTORY)
  file(MAKE_DIRECTORY "${d}")
  file(WRITE "${dest}" "${text}")
endfunction()

set(_src "${QTRAJ_DEPLOY_SOURCE}")
set(_etc "${_sysconf}/qtraj")
_qtraj_put("${_src}/qtraj-server.conf" "${_etc}" qtraj-server.conf TRUE TRUE)
_qtraj_put("${_src}/qtraj.env" "${_etc}" qtraj.env FALSE TRUE)
foreach(f cyclonedds-lan.xml cyclonedds-loopback.xml fastdds-profile.xml)
  _qtraj_put("${_src}/${f}" "${_etc}" ${f} FALSE TRUE)
endforeach()
foreach(f cyclonedds-secure-server.xml cyclonedds-secure-client.xml README.md)
  _qtraj_put("${_src}/security/${f}" "${_etc}/security" ${f} FALSE TRUE)
endforeach()
file(INSTALL "${_src}/security/qtraj-pki.sh" DESTINATION "${_etc}/security"
  FILE_PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE WORLD_READ WORLD_EXECUTE)
_qtraj_put("${_src}/qtraj-server.service" "${_unitdir}" qtraj-server.service TRUE FALSE)
_qtraj_put("${_src}/qtraj.sysusers" "${_sysusers}" qtraj.conf TRUE FALSE)
# The folder a task may name files in (task-dir); systemd's StateDirectory creates it too.
file(MAKE_DIRECTORY "$ENV{DESTDIR}${_state}/qtraj/tasks")
